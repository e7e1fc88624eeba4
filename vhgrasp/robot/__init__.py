"""The robot: ARMAR-6's model and placement (`armar6`), the arm's kinematics, IK and clearance
(`kinematics`), the underactuated hand's kinematic closing (`hand`), the controller's motion
segments for touches and grasps (`motion`, S2's and S8's moves) and the station's settings
(`station_config`: robot, table, camera, plant, object)."""
