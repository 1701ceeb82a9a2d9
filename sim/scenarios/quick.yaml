# Two objects, few frames, a short training from scratch (no pretraining to wait for): for tests and
# a first look. About 3 minutes of wall time on this 2-core machine (194 s measured, 2026-12-21), most of
# it the two trainings.
name: quick
seed: 3
objects:
  - {name: mug, class: mug, instance: 0, xy: [0.42, 0.16], yaw: 0.4}
  - {name: ball, class: ball, instance: 1, xy: [0.48, -0.12]}
  - {name: box, class: box, instance: 2, xy: [0.75, 0.05], yaw: 0.7}
distractors:
  - {name: duck, kind: duck, xy: [0.8, -0.3]}
teach:
  - {object: mug, name: mug}
  - {object: ball, name: ball}
session:
  record: {rate_hz: 2.0}
  arc: {waypoints: 18}
  train: {epochs: 2, image_size: 160, transfer: s}   # heads from scratch on the ImageNet backbone
heldout: {views_per_object: 4}
