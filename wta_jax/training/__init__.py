"""What every training algorithm uses: the pipeline from scenario sets to training inputs (``pipeline.py``) and
the driver (``driver.py``: seeds vmapped, chunks, orbax checkpoints, resume, metrics, learning curve, export)."""
