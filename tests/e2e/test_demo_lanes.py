"""scripts/lanes.sh, the demo's stage timing and side-by-side lanes: run in bash on tiny scripts."""

from __future__ import annotations

import signal
import subprocess
import time
from pathlib import Path

import pytest

LANES = Path(__file__).resolve().parents[2] / "scripts" / "lanes.sh"


def _run(tmp_path: Path, body: str) -> subprocess.CompletedProcess:
    script = tmp_path / "demo.sh"
    script.write_text(f"set -euo pipefail\nsource {LANES}\ntimings_init {tmp_path}/t.tsv\n{body}\n")
    return subprocess.run(["bash", str(script)], capture_output=True, text=True, timeout=60)


def _table(tmp_path: Path) -> list[list[str]]:
    rows = (tmp_path / "timings.md").read_text().splitlines()[2:]
    return [[c.strip() for c in row.strip("|").split("|")] for row in rows]


def test_lanes_run_side_by_side_and_the_table_reads_lane_by_lane(tmp_path: Path) -> None:
    t0 = time.monotonic()
    r = _run(
        tmp_path,
        """
stage "1. first"
echo main
slow() { stage "5. slow a"; sleep 1; echo a1; stage "5. slow b"; sleep 1; echo a2; }
quick() { stage "6. quick"; echo b1; }
lane slow slow
lane quick quick
join_lanes "5. + 6. both (wall)"
stage "7. last"
stage ""
timings_table "$(dirname "$0")/timings.md" 9
""",
    )
    assert r.returncode == 0, r.stderr
    assert time.monotonic() - t0 < 5
    lines = r.stdout.splitlines()
    assert lines[0] == "main"
    # every lane line is prefixed by its tag
    assert sorted(lines[1:]) == ["[quick] b1", "[slow] a1", "[slow] a2"]
    names = [row[0] for row in _table(tmp_path)]
    # the quick lane ended first, but the table keeps lane order, then the block's wall time
    assert names == [
        "1. first",
        "5. slow a",
        "5. slow b",
        "6. quick",
        "5. + 6. both (wall)",
        "7. last",
        "total",
    ]
    seconds = {row[0]: int(row[1]) for row in _table(tmp_path)}
    assert seconds["5. slow a"] >= 1 and seconds["5. slow b"] >= 1
    assert 2 <= seconds["5. + 6. both (wall)"] <= 4
    assert seconds["total"] == 9
    # nothing of the lanes is left behind beside the table
    assert sorted(p.name for p in tmp_path.iterdir()) == ["demo.sh", "t.tsv", "timings.md"]


def test_a_failing_lane_fails_the_join_after_the_others_finish(tmp_path: Path) -> None:
    r = _run(
        tmp_path,
        """
bad() { stage "5. bad"; echo before; false; echo never; }
good() { stage "6. good"; sleep 1; echo done > "$(dirname "$0")/good.out"; }
lane bad bad
lane good good
join_lanes "both"
echo "not reached"
""",
    )
    assert r.returncode != 0
    assert "[bad] before" in r.stdout and "never" not in r.stdout and "not reached" not in r.stdout
    assert "FAILED: lane bad" in r.stderr
    assert (tmp_path / "good.out").read_text() == "done\n"


@pytest.mark.parametrize("sig", ["TERM", "INT"])
def test_stopping_the_script_stops_its_lanes(tmp_path: Path, sig: str) -> None:
    script = tmp_path / "demo.sh"
    marker = tmp_path / "survived"
    script.write_text(f"""set -euo pipefail
source {LANES}
timings_init {tmp_path}/t.tsv
long() {{ sleep 3; touch {marker}; }}
lane long long
join_lanes "long"
""")
    # as from a terminal: a shell started with a signal ignored (pytest run as a background job of a
    # non-interactive shell ignores SIGINT) can neither trap nor receive it
    p = subprocess.Popen(
        ["bash", str(script)],
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
        preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL),
    )
    time.sleep(0.5)
    subprocess.run(["kill", f"-{sig}", str(p.pid)], check=True)
    assert p.wait(timeout=10) == {"TERM": 143, "INT": 130}[sig]
    time.sleep(3.5)
    assert not marker.exists()
