"""carfuse.stages: one entry function per workflow stage.

The workflow's scripts (``workflow/scripts/*.py``) are thin adapters that pass
``snakemake.input/params/output`` to these functions; the functions are plain
Python, so every stage can also be run and tested without Snakemake.

Importing this package installs :func:`carfuse.errors.install_excepthook`, so a job
that refuses its input ends with one sentence on stderr (exit status 1), not a
traceback; the rule's log keeps the traceback.
"""

from carfuse.errors import install_excepthook

install_excepthook()
