"""MuJoCo execution of plans: the arena (MjSpec assembly), wheel kinematics and tracking control, and the
closed- or open-loop run of a plan on the two-wheeled robot. Imports :mod:`planner` only."""
