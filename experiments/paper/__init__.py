"""The paper's experiments (section 6 of Ding et al. 2025), one module per table or figure: the budgets
(:mod:`~experiments.paper.suite`), Figs 5-10 (:mod:`~experiments.paper.curves`), Table 3
(:mod:`~experiments.paper.table3`), Tables 4-5 (:mod:`~experiments.paper.solve_time`), Figs 11-14
(:mod:`~experiments.paper.cost_weights`) and ``experiments/REPORT.md`` (:mod:`~experiments.paper.report`)."""
