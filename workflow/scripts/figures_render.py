"""Thin adapter: rules figures_<job> → carfuse.stages.figures.run_figures.

Output names are ``<figure id>_<format>``; the files of one figure share its id.
"""

from carfuse.stages.figures import run_figures

outputs = {}
for name, path in snakemake.output.items():
    outputs.setdefault(name.rsplit("_", 1)[0], []).append(path)
params = {"topic_map": snakemake.params.topic_map} if snakemake.params.topic_map else {}
run_figures(outputs, dict(snakemake.input.items()), params, log=snakemake.log[0])
