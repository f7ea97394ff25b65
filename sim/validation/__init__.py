"""Validation of a plan under uncertainty: Monte Carlo runs of the closed-loop MuJoCo execution over varied
conditions (conditions), their statistics with exact intervals (stats), a cross-entropy falsifier and the
margin to failure (falsify), and the files a validation writes (outputs). Imports execution and recording.
"""
