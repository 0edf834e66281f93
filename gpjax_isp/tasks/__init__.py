"""Task variables on the robot: grasp task variables over the potential (:mod:`.grasp`),
collision and joint-limit task variables (:mod:`.collision`), the fingertip variance task
(:mod:`.variance`), and the small pieces they share (:mod:`.common`)."""
