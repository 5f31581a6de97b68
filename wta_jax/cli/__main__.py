"""``python -m wta_jax.cli``: the ``wta`` command."""
import sys

from wta_jax.cli import main

sys.exit(main())
