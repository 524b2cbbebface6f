# The shipped everyday-action model (models/recogniser_everyday.npz), built by
#   edge-app train --recipe models/recipes/recogniser_everyday.yaml --out models/recogniser_everyday.npz
# Dataset sources are the raw public datasets; 'root' is relative to this file
# (EDGE_APP_SHARED_DATASETS overrides it).
format: edge-app-recipe/1
name: recogniser_everyday
root: ../../../shared/datasets
joint_set: canonical15
variant: auto          # chosen by leave-one-subject-out inside the training subjects
held_out_subjects: ["10"]   # of every dataset: the figures in the manifest are theirs
datasets:
  - key: KARD
    importer: kard
    source: KARD
    labels: {drink: drink, phone_call: phone_call, sit_down: sit_down, stand_up: stand_up,
             walk: walk, bend: bend, hand_clap: clap, horizontal_arm_wave: wave,
             high_arm_wave: wave, two_hand_wave: wave, take_umbrella: take_umbrella}
  - key: Florence3D
    importer: florence3d
    source: Florence3D
    labels: {drink: drink, answer_phone: phone_call, sit_down: sit_down, stand_up: stand_up,
             clap: clap, wave: wave, read_watch: read_watch, tight_lace: tie_shoelace,
             bow: bend}
  - key: UTKinect-Action3D
    importer: utkinect
    source: UTKinect-Action3D
    labels: {walk: walk, sitDown: sit_down, standUp: stand_up, pickUp: pick_up, carry: carry,
             push: push, pull: pull, waveHands: wave, clapHands: clap}
# MSR Action3D actions that are none of the everyday ones: background movement in the
# synthetic streams (hammer, hand catch, forward punch, high throw, draw x/tick/circle, side
# boxing, forward/side kick, tennis swing/serve, golf swing)
background:
  key: MSR Action3D
  importer: msr_action3d
  source: MSRAction3D
  labels: [a03, a04, a05, a06, a07, a08, a09, a12, a14, a15, a17, a18, a19]
spotter:
  kind: decoding
  # on top of the validated settings (stream_training.CHOSEN): pools capped to random subsets
  # of 3000 frames per class (~45k rows, a search under 1 ms on one core) and the decoder
  # tuned on the real recordings plus 60 of the synthetic streams
  settings: {pools: {class_rows: 3000, background_rows: 3000, compress: random},
             tune_synthetic: 60}
