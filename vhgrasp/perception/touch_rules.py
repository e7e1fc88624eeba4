"""The names of S2's touch rules (`vhgrasp.perception.exploration`), light to import (no numpy),
so that the evaluation's settings and the command line name them without loading the GPIS.

* "variance": the paper's: the touch where a contact tells most about the estimate (its GPIS
  variance), less a motion cost;
* "grasp_contacts": aimed at the decision: the touch that tells most about f where the
  fingers of the best grasps meet the estimate;
* "random": a random feasible candidate on the unseen side (the floor a rule has to beat);
* "oracle": chosen with the true surface, where the estimate misses the object most (the
  ceiling of a rule that touches where the estimate is wrong; evaluations only).
"""

TOUCH_RULES = ("variance", "grasp_contacts", "random", "oracle")
PAPER_RULE = "variance"
