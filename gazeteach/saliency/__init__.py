"""Saliency-aware gaze labels (ETRA'20 gaze-augmented GBVS, IROS'23 GA-GBVS / DGA-GBVS)."""

from .gbvs import GBVSConfig, feature_maps, ga_gbvs, gbvs, otsu_roi

__all__ = ["GBVSConfig", "feature_maps", "gbvs", "ga_gbvs", "otsu_roi"]
