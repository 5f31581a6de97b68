"""What every training algorithm uses: the configuration (``config.py``) and the driver (``driver.py``:
seeds vmapped, chunks, orbax checkpoints, resume, metrics, learning curve, export)."""
