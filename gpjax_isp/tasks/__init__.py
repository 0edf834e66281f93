"""Task variables on the robot: grasp task variables over the potential (:mod:`.grasp`) and
the fingertip variance task (:mod:`.variance`)."""
