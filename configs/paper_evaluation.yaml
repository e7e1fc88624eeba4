# The paper's force-closure evaluation (section VI) of the model card
# (models/scorer/MODEL_CARD.md, "Metrics"): 12 unseen objects of ../shared/objects' validation
# split x 10 random stable poses, 1 touch, the network, the network with the estimate check,
# the baseline and the oracle, seed 0.
#   vhgrasp evaluate --scenario configs/paper_evaluation.yaml --workers 2
#   ... --scenario configs/perfect_depth.yaml   (the same without the sensor's depth noise)
# Paths are as on the command line: relative to the working directory (the repository root).
station:
  objects_dir: ../shared/objects
objects:
  - cob-yellowsaltcube
  - drill
  - ele-YcbChipsCan-vhacd
  - ele-YcbMustardBottle
  - gag-ddg-ycb_077_rubiks_cube
  - gag-mujoco-Threshold_Porcelain_Teapot_White
  - ele-YcbPear-vhacd
  - gag-ddg-kit_Deodorant
  - gag-ddg-ycb_055_baseball
  - rl-004_sugar_box
  - ele-YcbHammer-vhacd
  - gag-mujoco-Lutein
evaluation:
  mode: fc
  touches: [1]
  trials: 10
  scorers: [dnn, dnn+check, baseline, oracle]
  seed: 0
