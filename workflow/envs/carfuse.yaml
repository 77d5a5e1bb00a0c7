# Conda environment of every rule (used with `snakemake --use-conda`). The default
# `make reproduce` runs the rules in the project's pinned .venv instead; both
# install the same pinned versions (requirements.lock).
channels:
  - conda-forge
dependencies:
  - python=3.11
  - pip
  - pip:
      - -r ../../requirements.lock
      - -e ../..
