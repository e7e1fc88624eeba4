"""The robot: ARMAR-6's model and placement (`armar6`), the arm's kinematics, IK and clearance
(`kinematics`), the underactuated hand's kinematic closing (`hand`, its compiled loops in
`closing_kernels`), the controller's motion segments for touches and grasps (`motion`, S2's and
S8's moves), what the arm can do as S2 and S7 ask it (`arm_queries`) and the station's settings
(`station_config`: robot, table, camera, plant, object)."""
