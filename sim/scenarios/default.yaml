# Four objects of different classes among others and two distractors; the person teaches the
# four in turn. `make demo` runs this one.
name: default
seed: 7
objects:
  - {name: mug, class: mug, instance: 1, xy: [0.50, 0.22], yaw: 2.2}
  - {name: bottle, class: bottle, instance: 0, xy: [0.62, -0.12]}
  - {name: box, class: box, instance: 1, xy: [0.74, 0.18], yaw: 0.5}
  - {name: banana, class: banana, instance: 2, xy: [0.47, -0.02], yaw: 1.2}
  - {name: bowl, class: bowl, instance: 0, xy: [0.86, -0.22]}
  - {name: ball, class: ball, instance: 3, xy: [0.45, -0.28]}
distractors:
  - {name: duck, kind: duck, xy: [0.88, 0.38]}
  - {name: lego, kind: lego, xy: [0.35, 0.40]}
teach:
  - {object: mug, name: mug}
  - {object: bottle, name: bottle}
  - {object: box, name: box}
  - {object: banana, name: banana}
heldout: {views_per_object: 12}
