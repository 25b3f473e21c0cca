"""
Beyond the robot's reach: the floor, the tilt, more modules
===========================================================

A simulated reach of the shipped family (sim-09) opens with the arm curled
tighter than two 5 cm STIFF-FLOP modules can bend, and then stretches.
At no scale, and with no tilt of the robot's base, can two modules put
their tip on the arm's at t = 0.2, 0.5 and 1. The transfer then tilts the
base as far as it helps, and aims the refinement at the nearest points the
robot can reach. What no policy can beat is ``Transfer.reach_floor_pct``,
drawn as a dashed line under five runs of RWR. With four modules the same
reach is within the robot's reach.
"""

import octoskill as o
import octoskill.datasets
from octoskill import plots

demo = next(d for d in octoskill.datasets.reaches() if d.name == "sim-09")
chain = o.decompose(o.smooth(demo))
two = o.transfer(chain, random_state=0)
print(f"two modules: base turned {two.mount_deg:.0f} degrees; floor {two.reach_floor_pct:.2f} %, "
      f"policy before refinement {two.initial_tip_error_pct:.2f} %")
exp = o.run_experiment(two.problem, n_runs=5, n_iter=20, methods=("rwr",), random_state=0)
plots.plot_errors(exp, two.reach_floor_pct)

# %%
# Four modules of the same length reach every target: the floor is 0, and
# refinement takes the error towards it.
four = o.transfer(chain, o.StiffFlop(n_modules=4), random_state=0)
print(f"four modules: floor {four.reach_floor_pct:.2f} %, policy before refinement "
      f"{four.initial_tip_error_pct:.2f} %")
exp4 = o.run_experiment(four.problem, n_runs=5, n_iter=20, methods=("rwr",), random_state=0)
best = min(exp4.runs["rwr"], key=lambda r: r.error_pct[-1])
plots.plot_errors(exp4, four.reach_floor_pct)
plots.plot_tips(four, best.policy)
