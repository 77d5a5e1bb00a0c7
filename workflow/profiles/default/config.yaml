# Local run on one machine (make reproduce). Cluster runs use workflow/profiles/slurm.
cores: 2
printshellcmds: true
rerun-incomplete: true
keep-going: false
show-failed-logs: true
