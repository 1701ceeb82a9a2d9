"""The simulated person's settings (``PersonConfig``, its presets) and what they teach (``TeachItem``)."""

from __future__ import annotations

from typing import Annotated, Literal

from pydantic import Field

from gazeteach.config import section, setting, setting_factory

from ..world import CameraSpec


@section
class PersonConfig:
    """The simulated person: the gaze, the headset, the answers. One validated section, as the
    session's settings are (gazeteach/config/base.py): strict types, the ranges below, and
    ``validate()`` for the pairs (a range of durations, of draws)."""

    head_position: tuple[float, ...] = setting(
        (1.35, 0.0, 0.8),
        doc="m, base_link: standing across the table",
    )
    gaze_rate_hz: float = setting(
        50.0,
        gt=0,
        doc="issue 2: 30-60 Hz (HoloLens 2: 59 Hz [seed L2861])",
    )
    fixation_s: tuple[float, ...] = setting(
        (0.15, 0.6),
        doc="issue 2: fixations of 150-600 ms",
    )
    saccade_s: tuple[float, ...] = setting(
        (0.03, 0.06),
        doc="typical saccade durations (our choice)",
    )
    offset_deg: float = setting(
        1.5,
        ge=0,
        le=90,
        doc="issue 2: systematic eye-tracker offset",
    )
    jitter_deg: float = setting(
        0.3,
        ge=0,
        le=90,
        doc="issue 2: per-sample noise (std)",
    )
    blink_rate_hz: float = setting(
        0.25,
        ge=0,
        doc="~15 blinks/min (our choice)",
    )
    blink_s: tuple[float, ...] = setting(
        (0.1, 0.3),
        doc="s; how long a blink lasts, drawn from this range (our choice)",
    )
    off_target_prob: float = setting(
        0.1,
        ge=0,
        le=1,
        doc="a glance elsewhere between fixations",
    )
    calibration_delay_s: float = setting(
        2.0,
        ge=0,
        doc="HRI'22 took 15-40 s by hand; shortened for the sim",
    )
    calibration_error_m: float = setting(
        0.003,
        ge=0,
        doc="HRI'22 median translation error 2-4.5 mm [seed L2963]",
    )
    calibration_error_deg: float = setting(
        1.0,
        ge=0,
        le=180,
        doc="HRI'22 medians 1.6-1.9 deg were camera->robot; ours: headset",
    )
    calibration_rate_hz: float = setting(
        10.0,
        gt=0,
        doc="republished like the original's TF publishers (10 Hz)",
    )
    confirm_iou: float = setting(
        0.5,
        ge=0,
        le=1,
        doc="issue 2: confirm when 3D IoU with the truth >= 0.5",
    )
    judge_box: Literal["truth", "ar", "ar_view"] = setting(
        "truth",
        doc=(
            'what that IoU is of: "truth", the box in base_link against the object (the ideal person); '
            '"ar", the box as the headset draws it (placed through the calibration\'s estimate of '
            "base_link, as the seed's AR interface does [seed L2790-2800]) against the object where it "
            'stands, in 3D; "ar_view", that drawn box against the object\'s own box as the person sees '
            "both from the eye: the 2D IoU of their outlines in the eye's view (the imperfect person). "
            "A person judges a hologram by eye: a shift along the line of sight barely shows, one "
            "across it does (our model; the seed states no criterion [seed L3229])"
        ),
    )
    reaction_s: float = setting(
        1.0,
        ge=0,
        doc="time to confirm / reject a shown box",
    )
    typing_s: float = setting(
        2.0,
        ge=0,
        doc="time to type a class name",
    )
    view: CameraSpec = setting_factory(
        lambda: CameraSpec(160, 120, 60.0, 0.05, 3.0),
        doc=(
            "the person's eye view, rendered to find the visible surface of the object looked at (1 "
            "Hz); 160x120 is ~4 mm per pixel at 1 m, plenty to pick fixation targets from, and 4x "
            "cheaper than 320x240"
        ),
    )
    scene_camera: CameraSpec = setting_factory(
        lambda: CameraSpec(800, 600, 55.0, 0.05, 4.0),
        doc=(
            "the headset's scene (world) camera, at the eye, pitched down at the table (IROS'20 mapped "
            "gaze from it by markers). 800x600 at 55 deg decodes all 8 table markers (measured); our "
            "choice."
        ),
    )
    scene_camera_pitch_deg: float = setting(
        45.0,
        ge=-90,
        le=90,
        doc="head bent down at the table (our choice)",
    )
    spatial_mesh_tris_per_m3: float = setting(
        1000.0,
        ge=0,
        doc=(
            "the headset's own scene hits (GazeBatch.hit): each ray cast against its spatial mesh, a "
            "coarse surface mesh the HoloLens builds of the room. Its density: 1000 triangles per cubic "
            "metre, the default of Microsoft's holographic spatial mapping sample "
            "(m_maxTrianglesPerCubicMeter); a surface crossing a cubic metre then has square cells of "
            "sqrt(2 / 1000) = 4.5 cm. Refreshed every 3.5 s when the scene changed (HoloToolkit's "
            "SpatialMappingObserver.TimeBetweenUpdates). 0: no hits."
        ),
    )
    spatial_mesh_update_s: float = setting(
        3.5,
        gt=0,
        doc="s between the spatial mesh's refreshes when the scene changed (above)",
    )
    spatial_mesh_fov_deg: float = setting(
        90.0,
        gt=0,
        le=180,
        doc="the view the mesh is built from, from the head's rest pose (our choice)",
    )
    # ---- the imperfect person (all off by default; PersonConfig.imperfect() turns them on)
    head_sway_m: float = setting(
        0.0,
        ge=0,
        doc='std of the head\'s position about its rest (imperfect: 1 cm, our choice: "a few cm")',
    )
    head_sway_deg: float = setting(
        0.0,
        ge=0,
        doc="std of its yaw / pitch about the rest (imperfect: 1 deg, our choice)",
    )
    head_sway_period_s: tuple[float, ...] = setting(
        (3.0, 8.0),
        doc="sway periods drawn from this range (slow postural sway, our choice)",
    )
    head_turn_fraction: float = setting(
        0.0,
        ge=0,
        le=1,
        doc="share of the gaze direction to the object the head turns (imperfect: 0.3)",
    )
    head_turn_tau_s: float = setting(
        0.4,
        ge=0,
        doc="time constant of that turn (our choice)",
    )
    latency_s: float = setting(
        0.0,
        ge=0,
        doc="stamp -> delivery of a gaze sample (imperfect: 0.1 s, our choice: tracker + Wi-Fi)",
    )
    gaze_interval_jitter: float = setting(
        0.0,
        ge=0,
        doc="std of a sample interval, share of the period (imperfect: 0.2)",
    )
    per_person: bool = setting(
        False,
        doc="draw offset, jitter, calibration error and stray share from the ranges below",
    )
    offset_deg_range: tuple[float, ...] = setting(
        (0.5, 2.5),
        doc="HoloLens 2: ~1.5 deg around the target (Microsoft's eye-tracking docs)",
    )
    jitter_deg_range: tuple[float, ...] = setting(
        (0.1, 0.5),
        doc="per-sample noise std (our choice, around the 0.3 deg default)",
    )
    calibration_error_m_range: tuple[float, ...] = setting(
        (0.002, 0.0045),
        doc="HRI'22 median translation errors 2-4.5 mm [seed L2963]",
    )
    calibration_error_deg_range: tuple[float, ...] = setting(
        (0.5, 1.9),
        doc="HRI'22 medians up to 1.6-1.9 deg [seed L2963]",
    )
    off_target_prob_range: tuple[float, ...] = setting(
        (0.05, 0.2),
        doc="stray glances (our choice, around the 0.1 default)",
    )
    fixation_targets: Literal["uniform", "centre_edges"] = setting(
        "uniform",
        doc=(
            "where fixations land: uniform over the visible silhouette (what the segmentation's part "
            "chooser assumes), or centre_edges: near the object's centre (the preferred viewing "
            "location, Nuthmann & Henderson 2010, J. Vision 10(8):20) and on its outline (edges attract "
            "fixations, Tatler, Baddeley & Gilchrist 2005, Vision Research 45)"
        ),
    )
    fixation_centre_sd: float = setting(
        0.25,
        gt=0,
        doc="centre_edges: Gaussian sd, share of the silhouette's extent (our choice)",
    )
    fixation_edge_share: float = setting(
        0.3,
        ge=0,
        le=1,
        doc="centre_edges: share of fixations on the outline (our choice)",
    )

    @classmethod
    def imperfect(cls, **overrides) -> "PersonConfig":
        """A person as imperfect as a real one (issue 23); values and sources above."""
        values = dict(
            gaze_rate_hz=30.0,  # HoloLens 2's eye-tracking API: ~30 Hz (Microsoft's docs; HRI'22: 59 Hz [seed L2861])
            head_sway_m=0.01,
            head_sway_deg=1.0,
            head_turn_fraction=0.3,
            latency_s=0.1,
            gaze_interval_jitter=0.2,
            per_person=True,
            fixation_targets="centre_edges",
            judge_box="ar_view",
        )
        return cls(**(values | overrides))

    def validate(self):
        """The checks across values that the fields' own ranges cannot make: each range of the
        person's draws or durations is a pair (low, high) of numbers at least 0, low first; the head
        stands somewhere (x, y, z)."""
        if len(self.head_position) != 3:
            raise ValueError(f"person.head_position needs x, y, z (m), got {self.head_position}")
        for k in (
            "fixation_s",
            "saccade_s",
            "blink_s",
            "head_sway_period_s",
            "offset_deg_range",
            "jitter_deg_range",
            "calibration_error_m_range",
            "calibration_error_deg_range",
            "off_target_prob_range",
        ):
            v = getattr(self, k)
            if len(v) != 2 or not 0 <= v[0] <= v[1]:
                raise ValueError(f"person.{k} must be a pair (low, high) with 0 <= low <= high, got {v}")


@section
class TeachItem:
    """One object the person teaches, and how they answer (a scenario's ``teach:`` item)."""

    object: str = setting(..., "the scene object's name")
    names: list[str] = setting(..., "what the person types, in order, when asked for a class name")
    rejects: int = setting(0, "reject this many correct boxes first (a mis-click: the box is then excluded)", ge=0)
    silent: bool = setting(False, "never answers")
    glances: dict[str, Annotated[float, Field(ge=0, le=1)]] = setting_factory(
        dict, "another object -> the share of the fixations on it (eyes that wander); together at most 1"
    )
    move_to: tuple[float, float] | None = setting(
        None, "m, base_link: where the person puts the object when asked to move it closer (None: never)"
    )
