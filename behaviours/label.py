"""Label: a label for every recorded frame of every taught object in view, by the configured
method (label.method: projection | ga-gbvs | dga-gbvs; saliency labels made online during Record
are reused; label.refine multiview: the projection of the object carved from all its views where
it could be made, else the saliency labels' outliers replaced by one box fitted to them all), then the
session's COCO file.

Reads: /teach/object_dir. Writes: /teach/labels."""

import os

from py_trees.common import Status

from gazeteach.dataset import label_dataset, labels_verdict
from gazeteach.failures import Reason
from gazeteach.keys import SESSION_STORE, TEACH_LABELS, TEACH_OBJECT_DIR

from .common import WorkerLeaf


def _label(job, dataset_root, cfg):
    def progress(share):
        job.progress = share

    out = label_dataset(dataset_root, cfg, check=job.check, progress=progress)
    return out | {"objects": {k: o["labels"] for k, o in out["objects"].items()}}


class Label(WorkerLeaf):
    READS = (TEACH_OBJECT_DIR,)
    WRITES = (TEACH_LABELS,)
    PHASE = "Label"
    ERROR_REASON = Reason.LABEL_ERROR

    def start(self):
        self.start_job(_label, self.get(SESSION_STORE).dataset, self.cfg.label)

    def on_success(self, result):
        self.bb.set(TEACH_LABELS, result)
        own = result["objects"].get(
            os.path.relpath(self.get(TEACH_OBJECT_DIR) or "", self.get(SESSION_STORE).dataset), {}
        )
        verdict, reason, text = labels_verdict(own)
        if verdict == "fail":
            return self.fail(reason, text)
        if verdict == "warn":
            self.backend.teacher.tell(text, level="warning")
        fb = own.get("fallback", 0) if own else 0
        self.feedback_message = f"{self.cfg.label.method}: {result['images']} images, {result['annotations']} boxes" + (
            f" ({fb} of this object's by projection: no gaze or no salient blob)" if fb else ""
        )
        return Status.SUCCESS
