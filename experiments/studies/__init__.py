"""The project's own studies beyond the paper: the RL baselines at GSPPO's budget and their tuning, anytime
planning, NPE's plasticity, imitation of exact plans (and how the shipped policy was made), policies across sizes,
the best of 64 rollouts and the held-out evaluation of one policy. ``RETIRED.md`` lists the probes whose code is
gone and where their results are."""
