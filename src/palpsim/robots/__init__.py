"""Robot kinematics: PI H-820 hexapod (:mod:`.hexapod`) and Fanuc M-6iB arm (:mod:`.arm`)."""
