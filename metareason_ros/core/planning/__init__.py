"""Stage 2, planning: OMPL set-up, the anytime run, profile recording, stop handle, work clock,
worker process; the profile maths.
"""
