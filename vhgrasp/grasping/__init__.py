"""From an estimate to a grasp: S4's skeleton and surface planners (`planners`), S5's
geometric filter (`filtering`), the GPIS baseline score (`baseline`), S7's selection and its
estimate check (`selection`), and the one composition of plan -> filter -> score -> select
(`decision`). The judge of a grasp on the true object lives here too: the hand's closing
against a signed distance field (`sdf`, `ground_truth`) scored by force closure (`quality`,
`friction`)."""
