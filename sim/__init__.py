"""Execution, recording and the application around the planner, in three layers that import downwards only:

    sim.app        the command line and the experiments          -> sim.recording, sim.execution, planner
    sim.recording  Rerun recordings (.rrd), written and read       -> sim.execution, planner
    sim.execution  the MuJoCo arena, control and closed-loop runs  -> planner
"""
