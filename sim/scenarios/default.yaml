# Four objects of different classes among two others and two distractors; the person teaches the
# four in turn. `make demo` runs this one. Taught objects stand within the Panda's reach for a
# 45-degree ring (x 0.35-0.55 m: 64-89 % of the ring reachable, measured).
name: default
seed: 7
objects:
  - {name: mug, class: mug, instance: 1, xy: [0.36, 0.28], yaw: 2.2}
  - {name: bottle, class: bottle, instance: 2, xy: [0.42, -0.10]}
  - {name: box, class: box, instance: 1, xy: [0.38, -0.32], yaw: 0.5}
  - {name: banana, class: banana, instance: 2, xy: [0.55, 0.10], yaw: 1.2}
  - {name: bowl, class: bowl, instance: 0, xy: [0.82, -0.30]}
  - {name: ball, class: ball, instance: 3, xy: [0.80, 0.25]}
distractors:
  - {name: duck, kind: duck, xy: [0.90, 0.45]}
  - {name: lego, kind: lego, xy: [0.78, 0.0]}
teach:
  - {object: mug, name: mug}
  - {object: bottle, name: bottle}
  - {object: box, name: box}
  - {object: banana, name: banana}
session:
  # the demo keeps the former 160 px detector input (the default is 240 px, for OMD's 2 cm cutlery): its
  # chunky objects need no more, and at 240 px its first object's training alone took 7 minutes here
  train: {image_size: 160}
  record: {rate_hz: 3.0}    # seed ~5 Hz; 3 Hz gives ~135 frames per object (unseen-instance mAP50 0.70, measured)
heldout: {views_per_object: 12}
