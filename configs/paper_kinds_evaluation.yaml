# The force-closure evaluation on the paper's Fig. 4 kinds (models/scorer/MODEL_CARD.md): per
# kind the closest unseen object, as configs/paper_kinds.csv lists them (and why), x 10
# random stable poses, 1 touch, the four scorers, seed 0.
#   vhgrasp evaluate --scenario configs/paper_kinds_evaluation.yaml --workers 2
# Paths are as on the command line: relative to the working directory (the repository root).
station:
  objects_dir: ../shared/objects
objects: [configs/paper_kinds.csv]
evaluation:
  mode: fc
  touches: [1]
  trials: 10
  scorers: [dnn, dnn+check, baseline, oracle]
  seed: 0
