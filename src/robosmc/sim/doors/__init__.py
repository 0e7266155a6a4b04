"""URDF robots in the one loop: the door loop (:mod:`.derive`), one run (:mod:`.single`) and
many runs in lock step (:mod:`.batch`), with Pinocchio serving the dynamics."""
