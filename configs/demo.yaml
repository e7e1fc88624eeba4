# The demo (`make demo`, `vhgrasp demo`): ARMAR-6 at the table with the procedural
# soup-can-sized cylinder in its canonical pose; one touch; the shipped network (S6) and
# the paper's S7; seed 0. Every other setting is the default of systems/scenario.py.
#   vhgrasp run --scenario configs/demo.yaml --replay out/demo.html --figure out/demo.png
station:
  object_name: cylinder
  object_seed: null
pipeline:
  touches: 1
  scorer: dnn
  seed: 0
checkpoint: null
