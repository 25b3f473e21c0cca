"""
Transfer and refinement: RWR, PoWER and CMA-ES
==============================================

The transferred robot policy refined by three methods on the same budget,
over a few independent runs (``octoskill demo`` runs 30 runs x 40
iterations), and the robot before and after.
"""

import octoskill as o
from octoskill import plots

chain = o.decompose(o.smooth(o.synthetic_reach(seed=0)))
tr = o.transfer(chain)
exp = o.run_experiment(tr.problem, n_runs=5, n_iter=20, random_state=0)
for method in exp.runs:
    final = exp.errors(method)[:, -1]
    print(f"{method}: {final.mean():.3f} +- {final.std():.3f} % after 20 iterations")
plots.plot_errors(exp)

# %%
# The best RWR run's robot against the octopus arm, and its module
# parameters within the hardware limits.
best = min(exp.runs["rwr"], key=lambda r: r.error_pct[-1])
plots.plot_tips(tr, best.policy)
plots.plot_module_parameters(tr, best.policy)
