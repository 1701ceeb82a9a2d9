"""Checkpoints: a trained model's state with its metadata, and loading one back."""

from __future__ import annotations

from .model import _torch, build_model


def _state_bytes(model, meta: dict, **extra) -> bytes:
    import io

    torch, _ = _torch()
    buf = io.BytesIO()
    torch.save({"state_dict": model.state_dict(), "meta": meta, **extra}, buf)
    return buf.getvalue()


def checkpoint_meta(path: str) -> dict:
    """A checkpoint's meta (model, categories, image size, config, epoch) without building the model."""
    torch, _ = _torch()
    return torch.load(path, map_location="cpu", weights_only=False)["meta"]


def load_model(path: str):
    torch, _ = _torch()
    ck = torch.load(path, map_location="cpu", weights_only=False)
    meta = ck["meta"]
    cfg = meta.get("config", {})
    model = build_model(
        meta["model"],
        len(meta["categories"]) + 1,
        meta["image_size"],
        backbone=cfg.get("backbone", "imagenet"),
        load=False,
        # a checkpoint from before train.box_vote detects as it was trained and measured: NMS alone
        box_vote=cfg.get("box_vote", 0.0),
        flip=cfg.get("test_flip", False),
    )
    model.load_state_dict(ck["state_dict"])
    model.eval()
    return model, meta
