"""The tests' tiny GSPPO training configuration, shared by the modules that train: compiling a training program
is most of such a test's time, so they share one config, seed count and chunk length (one program per process)."""
from wta_jax.agents.gsppo import GsppoConfig

TINY = dict(num_envs=16, num_steps=8, seq_len=4, update_epochs=2, num_minibatches=2, hidden=16)
SHARED = GsppoConfig(updates=40, lr_start=3e-3, lr_end=1e-3, **TINY)  # learns on the tiny Zug set
SEEDS, CHUNK = 2, 20
