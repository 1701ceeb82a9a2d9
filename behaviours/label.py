"""Label: a label for every recorded frame of every taught object in view, by the configured
method (label.method: projection | ga-gbvs | dga-gbvs; saliency labels made online during Record
are reused; label.refine multiview: the projection of the object carved from all its views where
it could be made, else the saliency labels' outliers replaced by one box fitted to them all), then the
session's COCO file.

Reads: /teach/object_dir. Writes: /teach/labels."""

import os

from py_trees.common import Status

from gazeteach.dataset import (
    consistent_boxes,
    hull_object,
    label_object_dir,
    labels_verdict,
    load_object,
    object_dirs,
    register_object,
    write_coco,
)
from gazeteach.failures import Reason
from gazeteach.keys import SESSION_STORE, TEACH_LABELS, TEACH_OBJECT_DIR
from gazeteach.storage import read_json

from .common import WorkerLeaf


def _label(job, dataset_root, cfg):
    dirs = [d for d in object_dirs(dataset_root)]
    for d in dirs:  # where the wrist saw each object, its shape from every view (label.refine multiview): made
        if read_json(os.path.join(d, "object.json")).get("status") == "complete":  # once, kept in object.json
            register_object(d, cfg)
            job.check()
            hull_object(d, cfg)
    taught = [load_object(d) for d in dirs]
    taught = [t for t in taught if t.get("status") == "complete"]
    out = {}
    for k, t in enumerate(taught):
        job.check()
        out[os.path.relpath(t["dir"], dataset_root)] = label_object_dir(t["dir"], taught, cfg)
        job.progress = (k + 1) / len(taught)
    for t in taught:  # where the carving was refused: the saliency boxes made consistent by one fitted box
        job.check()
        consistent_boxes(t["dir"], cfg)
    coco = write_coco(dataset_root)
    return {"objects": out, "images": len(coco["images"]), "annotations": len(coco["annotations"])}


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
