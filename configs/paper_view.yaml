# The paper's view of an object: each object turned uniformly at random in 3D (the paper
# rotates and scales every object at random) and held where it is put, seen by the head camera
# with its depth noise on. Sight alone sees less of such an object than of one resting in a
# stable pose, so the touch has more to add. Force-closure evaluations and training data only
# (the closed loop lifts the object, which a held one cannot be). A scenario to layer over another:
#   vhgrasp evaluate --scenario configs/paper_kinds_evaluation.yaml --scenario configs/paper_view.yaml
#   vhgrasp generate --scenario configs/paper_view.yaml ...
station:
  object_orientation: any
