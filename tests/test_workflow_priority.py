"""The scheduling priorities of the default DAG (workflow/rules/common.smk).

The stationary log and the noise stage come first, then the identification's logs
and stages, then the rest (0): ``snakemake -n`` prints each job's priority when it is
not 0. Reference: the priorities stated in common.smk, read back from Snakemake's own
dry-run job list (what the scheduler uses), so a renamed log or a dropped directive
fails here.
"""

from __future__ import annotations

import re
import subprocess
import sys
from pathlib import Path

import pytest
from conftest import REPO

SNAKEMAKE = Path(sys.executable).with_name("snakemake")


def _job_priorities(workdir: Path) -> dict[str, int]:
    res = subprocess.run(
        [str(SNAKEMAKE), "-s", str(REPO / "Snakefile"), "-d", str(workdir), "-n", "--cores", "1"],
        capture_output=True,
        text=True,
        timeout=300,
        cwd=REPO,
    )
    assert res.returncode == 0, (res.stdout + res.stderr)[-3000:]
    prios = {}
    # one block per job: "rule <name>:" ... "output: <first>, ..." ... "priority: N"
    for block in re.split(r"\n(?=(?:local)?rule \w+:)", res.stdout):
        head = re.match(r"(?:local)?rule (\w+):", block)
        out = re.search(r"^\s+output: ([^,\n]+)", block, re.M)
        if not head or not out:
            continue
        prio = re.search(r"^\s+priority: (\d+)", block, re.M)
        prios[f"{head.group(1)}:{out.group(1)}"] = int(prio.group(1)) if prio else 0
    return prios


@pytest.mark.slow
def test_upstream_stages_come_first(tmp_path):
    p = _job_priorities(tmp_path)
    sim = {k.split(":", 1)[1]: v for k, v in p.items() if k.startswith("simulate:")}
    noise = [v for k, v in p.items() if k.startswith("noise:")]
    vid = [v for k, v in p.items() if k.startswith("vehicle_id:")]
    assert sim["results/simulate/stationary.mcap"] > sim["results/simulate/ident.mcap"] > 0
    assert sim["results/simulate/motor_bench_drive.mcap"] > 0
    assert sim["results/simulate/paper.mcap"] == 0
    assert noise and vid and noise[0] > vid[0] > 0
