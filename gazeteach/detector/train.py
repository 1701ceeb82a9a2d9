"""The training loop: epochs over a DetectionSet (the frozen part's features cached under TL-F),
validation, checkpoints."""

from __future__ import annotations

import math
import os
import time
from dataclasses import asdict, dataclass, field

import numpy as np

from ..config import TrainConfig
from ..failures import Reason
from ..storage import atomic_write_bytes, atomic_write_json
from .checkpoints import _state_bytes
from .data import DetectionSet, _augment, _to_targets
from .errors import DatasetError, TrainingError, WeightsError
from .evaluate import coco_evaluate
from .model import _torch, build_model, predict
from .transfer import apply_transfer, load_detector_weights, warm_start


class _Batches:
    """What the training steps train on: fresh augmentations through the model's forward, or the
    cached output of its frozen layers (gazeteach/featcache.py): box-head features of sampled
    RoIs under TL-F, body feature maps when the ImageNet body is frozen (S)."""

    def __init__(self, model, train: DetectionSet, cfg: TrainConfig, cache, job=None):
        from .. import featcache

        self.model, self.train, self.aug, self.job = model, train, _augment(cfg.hue_jitter, cfg.grayscale), job
        self.batch_size, self.seed = cfg.batch_size, cfg.seed
        self.level = featcache.level(model) if cfg.cache_augmentations > 0 else None
        self.cache = None
        if self.level is not None:
            self.fc, self.keep = featcache, cfg.cache_augmentations
            self.cache = cache if cache is not None else featcache.FeatureCache()
            self.tag = featcache.frozen_digest(model)
            self.digests = [
                featcache.image_digest(im, b, l) for im, b, l in zip(train.images, train.boxes, train.labels)
            ]
            # what the augmented image depends on: the image and its own boxes (the crop is chosen on them)
            self.own_digests = [
                featcache.image_digest(im, b[o], l[o]) if o.any() else d
                for im, b, l, o, d in zip(train.images, train.boxes, train.labels, train.own, self.digests)
            ]

    def epoch(self, epoch: int, order) -> list:
        """The batches of one epoch (index lists)."""
        if self.level != "body":
            return [order[k : k + self.batch_size] for k in range(0, len(order), self.batch_size)]
        a = epoch % self.keep
        for n, i in enumerate(order):  # every entry first: batches are grouped by padded size
            if self.job is not None and n % 8 == 0:
                self.job.check()
                self.job.status = f"epoch {epoch + 1}: frozen features of augmentation {a + 1}, {n}/{len(order)} images"
            self.entry(int(i), a)
        torch, _ = _torch()  # the steps' RPN and RoI sampling: the same whether the entries were made now or before
        torch.manual_seed(self.fc.entry_seed(self.seed, "epoch", epoch))
        return self.fc.grouped_batches([int(i) for i in order], lambda i: self.entry(i, a)["canvas"], self.batch_size)

    def losses(self, idx, epoch: int, device) -> dict:
        if self.level is None:
            imgs, tgts = _to_targets(self.train, idx, self.aug)
            imgs = [im.to(device) for im in imgs]
            tgts = [{kk: v.to(device) for kk, v in t.items()} for t in tgts]
            return self.model(imgs, tgts)
        entries = [self.entry(int(i), epoch % self.keep) for i in idx]
        return self.fc.roi_loss(self.model, entries) if self.level == "roi" else self.fc.body_loss(self.model, entries)

    def entry(self, i: int, a: int):
        torch, _ = _torch()
        key = (self.level, self.tag, self.digests[i], a, self.seed)
        e = self.cache.train.get(key)
        if e is None:
            own = self.own_digests[i]
            torch.manual_seed(self.fc.entry_seed(self.seed, own, a))  # the augmentation and RoI sampling
            imgs, tgts = _to_targets(self.train, [i], self.aug)
            frame = (self.level, self.tag, own, a, self.seed)
            same = self.cache.frames.get(frame) if self.level == "body" else None
            if same is not None:  # the same augmented image with other labels: its body maps hold
                e = self.cache.train[key] = self.fc.body_entry_with_target(same, tgts[0])
                self.cache.retargeted += 1
            else:
                make = self.fc.roi_entry if self.level == "roi" else self.fc.body_entry
                e = self.cache.train[key] = make(self.model, imgs[0], tgts[0])
                self.cache.frames[frame] = e
                self.cache.computed += 1
        else:
            self.cache.reused += 1
        return e

    def predict(self, ds: DetectionSet, score_threshold: float):
        """Predictions on ``ds`` (validation); from cached eval entries when the model has them."""
        if self.level is None:
            return predict(self.model, ds.images, score_threshold=score_threshold, flip=False)
        return predict_cached(self.model, ds, self.cache, score_threshold, tag=self.tag)


def predict_cached(model, ds: DetectionSet, cache, score_threshold: float = 0.05, tag: str | None = None):
    """predict() for a model with frozen layers (featcache.level): each image's frozen output is
    computed once (kept in ``cache``), then only the layers that train run. Gives the same
    detections as predict(flip=False): the validation that picks the epoch does not flip."""
    torch, _ = _torch()
    from .. import featcache

    level = featcache.level(model)
    if level is None:
        return predict(model, ds.images, score_threshold=score_threshold, flip=False)
    tag = tag or featcache.frozen_digest(model)
    make, run = (
        (featcache.eval_entry, featcache.predict_entry)
        if level == "roi"
        else (featcache.body_entry, featcache.body_predict)
    )
    model.eval()
    out = []
    for im in ds.images:
        key = (level, tag, featcache.image_digest(im, np.zeros((0, 4)), np.zeros(0)))
        e = cache.eval.get(key)
        if e is None:
            x = torch.from_numpy(np.ascontiguousarray(im)).permute(2, 0, 1).float() / 255.0
            e = cache.eval[key] = make(model, x)
        r = run(model, e)
        keep = r["scores"] >= score_threshold
        out.append({k2: v[keep].numpy() for k2, v in r.items()})
    return out


@dataclass
class _Progress:
    """Where a training stands: what last.pt holds for ``resume``."""

    history: list = field(default_factory=list)  # one record per epoch done
    best: dict | None = None  # {"epoch", "val"} of the best epoch so far
    # that epoch's validation figures in train.select's order, or (epoch, 0) without validation
    best_key: tuple = (-1.0, -1.0)
    it: int = 0  # steps done
    start: int = 0  # epochs done


def train_detector(
    train: DetectionSet,
    val: DetectionSet,
    categories: list[dict],
    cfg: TrainConfig,
    out_dir: str,
    job=None,
    log=print,
    init_from: str | None = None,
    resume: bool = False,
    progress=None,
    weights_path: str | None = None,
    cache=None,
) -> dict:
    """SGD with warm-up and step decay; a checkpoint per epoch (epoch_NNN.pt, and last.pt with
    the optimiser for ``resume``); the best epoch by validation (train.select) as best.pt.
    ``cfg.transfer``: tlf / tlu start from the detector weights in ``weights_path`` (the caller
    resolves ``cfg.weights``: a file, or the pretraining it provides); s from the ImageNet
    backbone alone. ``init_from``: a previous checkpoint to warm-start from (then
    ``cfg.warm_epochs``; the variant's freezing still holds). ``cache``: a
    featcache.FeatureCache to reuse across trainings (TL-F). ``progress(it, total, loss)``:
    called every step (a progress bar).
    Returns {"best_epoch", "history", "val": metrics of the best epoch, "model_path", ...}."""
    torch, _ = _torch()
    _check_inputs(train, categories, cfg, init_from, weights_path)
    torch.manual_seed(cfg.seed)
    device = torch.device("cuda" if torch.cuda.is_available() else "cpu")
    model, epochs, transfer = _start_model(cfg, categories, init_from, weights_path)
    model.to(device)
    opt = torch.optim.SGD(
        [p for p in model.parameters() if p.requires_grad],
        lr=cfg.lr,
        momentum=cfg.momentum,
        weight_decay=cfg.weight_decay,
    )
    lr_at = _lr_schedule(cfg, max(1, math.ceil(len(train) / cfg.batch_size)) * epochs)
    batches = _Batches(model, train, cfg, cache, job)
    os.makedirs(out_dir, exist_ok=True)
    last_path = os.path.join(out_dir, "last.pt")
    state = _Progress()
    if resume and os.path.exists(last_path):
        state = _resume(last_path, model, opt, cfg, categories)
        log(f"  resuming after epoch {state.start} of {epochs}")
    if job is not None:
        job.history = state.history  # read live (the dashboard's loss / AP curve)
    meta = {"model": cfg.model, "categories": categories, "image_size": cfg.image_size, "config": asdict(cfg)}
    frozen_bn = [
        m
        for m in model.modules()
        if isinstance(m, torch.nn.modules.batchnorm._BatchNorm) and not any(p.requires_grad for p in m.parameters())
    ]
    for epoch in range(state.start, epochs):
        model.train()
        for m in frozen_bn:  # frozen layers keep their batch-norm statistics too
            m.eval()
        t0 = time.time()
        try:
            losses = _train_epoch(
                batches, opt, lr_at, state, epoch, epochs, len(train), cfg.seed, device, out_dir, job, progress
            )
            val_m = coco_evaluate(val, batches.predict(val, cfg.score_threshold), categories) if len(val) else {}
        except (torch.OutOfMemoryError, MemoryError) as e:
            raise TrainingError(
                Reason.TRAIN_OUT_OF_MEMORY,
                f"out of memory at epoch {epoch + 1} ({type(e).__name__}); lower train.batch_size or "
                f"train.image_size. The checkpoints of the epochs before are kept in {out_dir} "
                "(continue with resume)",
            ) from None
        rec = {
            "epoch": epoch + 1,
            "loss": float(np.mean(losses)),
            "seconds": time.time() - t0,
            "val_AP50": val_m.get("AP50"),
            "val_AP": val_m.get("AP"),
        }
        state.history.append(rec)
        log(
            f"  epoch {epoch + 1}/{epochs}  loss {rec['loss']:.3f}  "
            f"val AP50 {float('nan') if rec['val_AP50'] is None else rec['val_AP50']:.3f}  "
            f"({rec['seconds']:.0f} s)"
        )
        _save_epoch(out_dir, model, opt, meta, state, epoch, val_m)
    result = {
        "best_epoch": state.best["epoch"],
        "val": state.best["val"],
        "history": state.history,
        "model_path": os.path.join(out_dir, "best.pt"),
        "device": str(device),
        "train_images": len(train),
        "val_images": len(val),
        "warm_start_from": init_from,
        "transfer": transfer,
        "weights": weights_path if cfg.transfer != "s" else None,
    }
    if batches.cache is not None:
        result["feature_cache"] = {
            "computed": batches.cache.computed,
            "reused": batches.cache.reused,
            "retargeted": batches.cache.retargeted,
            "mb": round(batches.cache.nbytes / 2**20, 1),
        }
    atomic_write_json(os.path.join(out_dir, "metrics.json"), result)
    return result


def _check_inputs(train: DetectionSet, categories: list[dict], cfg: TrainConfig, init_from, weights_path):
    if len(train) == 0:
        raise DatasetError("there are no training images (no labelled frames); record and label an object first")
    if not categories:
        raise DatasetError("the dataset has no categories")
    if cfg.transfer in ("tlf", "tlu") and not init_from and not weights_path:
        raise WeightsError(
            f"train.transfer={cfg.transfer} starts from detector weights, and none were given "
            "(train.weights: 'pretrain' or a file); train.transfer=s needs none"
        )


def _start_model(cfg: TrainConfig, categories: list[dict], init_from, weights_path):
    """(the model to train, its epochs, what was transferred into it): a warm start from a previous
    checkpoint, the detector weights (tlf, tlu), or the ImageNet backbone alone (s)."""
    # a warm start or detector weights overwrite the backbone: no need to read the ImageNet file first
    model = build_model(
        cfg.model,
        len(categories) + 1,
        cfg.image_size,
        backbone=cfg.backbone,
        load=cfg.transfer == "s" and not init_from,
        box_vote=cfg.box_vote,
        flip=cfg.test_flip,
    )
    epochs, transfer = cfg.epochs, None
    if init_from:
        warm_start(model, init_from)
        epochs = cfg.warm_epochs
    elif cfg.transfer in ("tlf", "tlu"):
        transfer = load_detector_weights(model, weights_path)
    return model, epochs, (transfer or {}) | apply_transfer(model, cfg.transfer)


def _lr_schedule(cfg: TrainConfig, total: int):
    """The learning rate at step ``it``: a linear warm-up over ``warmup_iters``, then x0.1 at each
    of ``lr_steps`` (fractions of the ``total`` nominal steps)."""
    milestones = [int(f * total) for f in cfg.lr_steps]

    def lr_at(it):
        w = min(1.0, (it + 1) / max(1, cfg.warmup_iters))
        return cfg.lr * (0.001 + 0.999 * w) * (0.1 ** sum(it >= m for m in milestones))

    return lr_at


def _resume(last_path: str, model, opt, cfg: TrainConfig, categories: list[dict]) -> _Progress:
    """The model, optimiser and progress of ``last.pt``, when it is this training's."""
    torch, _ = _torch()
    ck = torch.load(last_path, map_location="cpu", weights_only=False)
    if ck["meta"]["model"] != cfg.model or ck["meta"]["categories"] != categories:
        raise TrainingError(
            Reason.TRAIN_ERROR,
            f"{last_path} is a {ck['meta']['model']} run on other classes; train into a new directory",
        )
    model.load_state_dict(ck["state_dict"])
    opt.load_state_dict(ck["optimizer"])
    # the best so far, keyed by this training's train.select (a run cut before the setting kept AP50's key)
    best_key = (
        _best_key(ck["best"]["val"], cfg.select, ck["best"]["epoch"] - 1) if ck["best"] else tuple(ck["best_key"])
    )
    return _Progress(ck["history"], ck["best"], best_key, ck["it"], ck["meta"]["epoch"])


def _best_key(val_m: dict, select: str, epoch: int) -> tuple:
    """An epoch's rank for best.pt: train.select's validation figure, then the other; without a
    validation set, the later epoch."""
    first, then = ("AP50", "AP") if select == "AP50" else ("AP", "AP50")
    return (val_m.get(first) or 0.0, val_m.get(then) or 0.0) if val_m else (epoch, 0.0)


def _train_epoch(batches, opt, lr_at, state: _Progress, epoch, epochs, n_train, seed, device, out_dir, job, progress):
    """One epoch's steps; returns their losses (``state.it`` counts them)."""
    torch, _ = _torch()
    # each epoch's order and augmentations come from its own seed: a resumed training repeats the epochs it lost
    torch.manual_seed(seed * 1000 + epoch)
    order = np.random.default_rng(seed * 1000 + epoch).permutation(n_train)
    losses = []
    epoch_batches = batches.epoch(epoch, order)
    # batches grouped by padded size (cached S) can outnumber the nominal steps the lr milestones use:
    # progress counts the batches there are
    shown_total = state.it + len(epoch_batches) * (epochs - epoch)
    for idx in epoch_batches:
        if job is not None:
            job.check()
        for g in opt.param_groups:
            g["lr"] = lr_at(state.it)
        loss = sum(batches.losses(idx, epoch, device).values())
        if not torch.isfinite(loss):
            raise TrainingError(
                Reason.TRAIN_ERROR,
                f"training diverged at epoch {epoch + 1} (loss {loss.item()}); lower train.lr. "
                f"The checkpoints of the epochs before are kept in {out_dir}",
            )
        opt.zero_grad()
        loss.backward()
        opt.step()
        losses.append(loss.item())
        state.it += 1
        if job is not None:
            job.progress = min(1.0, state.it / shown_total)
            job.status = f"epoch {epoch + 1}/{epochs} loss {np.mean(losses):.3f}"
        if progress is not None:
            progress(state.it, shown_total, float(np.mean(losses)))
    return losses


def _save_epoch(out_dir: str, model, opt, meta: dict, state: _Progress, epoch: int, val_m: dict):
    """epoch_NNN.pt; best.pt when this epoch is the best so far (by train.select's validation figure,
    then the other; the last without validation); last.pt with the optimiser and the progress, for resume."""
    ckpt = _state_bytes(model, meta | {"epoch": epoch + 1})
    atomic_write_bytes(os.path.join(out_dir, f"epoch_{epoch + 1:03d}.pt"), ckpt)
    key = _best_key(val_m, meta["config"]["select"], epoch)
    if key >= state.best_key:
        state.best_key, state.best = key, {"epoch": epoch + 1, "val": {k: v for k, v in val_m.items() if k != "curves"}}
        atomic_write_bytes(os.path.join(out_dir, "best.pt"), ckpt)
    extra = dict(history=state.history, best=state.best, best_key=list(state.best_key), it=state.it)
    atomic_write_bytes(
        os.path.join(out_dir, "last.pt"),
        _state_bytes(model, meta | {"epoch": epoch + 1}, optimizer=opt.state_dict(), **extra),
    )
