"""carfuse.stages: one entry function per workflow stage.

The workflow's scripts (``workflow/scripts/*.py``) are thin adapters that pass
``snakemake.input/params/output`` to these functions; the functions are plain
Python, so every stage can also be run and tested without Snakemake.
"""
