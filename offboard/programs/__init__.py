"""What is flown once the vehicle is in the daemon's hands, one file per program:

* :mod:`~offboard.programs.takeoff_land`: ``offboard fly``'s self-armed flight (pre-stream, OFFBOARD, arm,
  take-off, the mission, landing, disarm);
* :mod:`~offboard.programs.engaged`: ``offboard serve``'s engaged mission (the join from where the pilot
  handed the vehicle over, the mission, then hold, Hold or Land);
* :mod:`~offboard.programs.legs`: the reference legs they share.
"""
