"""The demo's gate for an external coil driver: the conformance suite in process
(`./capsule coil-check --driver NAME --json`) with the settings the driver node will get, run
before the driver drives anything, so the run says whether that driver has passed."""
from __future__ import annotations

import json
import subprocess
from capsule_graph import exits


class CoilCheckRefused(ValueError):
    """The driver cannot be checked at all (not installed, a bad setting): bad input."""


def check_sets(coil_params: list[str]) -> list[str]:
    """`--coil-param coil.X:=V` items as coil-check's `--set coil.X=V` (the limits and the
    driver's own settings; the node's own parameters, e.g. update_rate, are not the driver's)."""
    out: list[str] = []
    for item in coil_params:
        k, sep, v = item.partition(":=")
        if sep and k.startswith("coil."):
            out += ["--set", f"{k}={v}"]
    return out


def precheck(py: str, cli: str, driver: str, coil_params: list[str], cwd: str) -> dict:
    """{"passed", "failed": [check names], "summary"} of the in-process checks; raises
    CoilCheckRefused with coil-check's one line when it refuses the driver or a setting."""
    r = subprocess.run([py, cli, "coil-check", "--driver", driver, "--json", *check_sets(coil_params)],
                       capture_output=True, text=True, cwd=cwd)
    if r.returncode == exits.BAD_INPUT or not r.stdout.strip().startswith("{"):
        raise CoilCheckRefused((r.stderr.strip() or r.stdout.strip() or f"coil-check exit {r.returncode}")
                               .splitlines()[-1])
    res = json.loads(r.stdout)
    rows = res["checks"]
    failed = [c["check"] for c in rows if not c["passed"]]
    summary = (f"{len(rows) - len(failed)}/{len(rows)} passed"
               + (f"; FAILED: {', '.join(failed)}" if failed else ""))
    detail = "; ".join(f"{c['check']}: {c['measured']} (limit {c['limit']})" for c in rows if not c["passed"])
    return {"driver": res["driver"], "mode": res["mode"], "passed": bool(res["passed"]), "failed": failed,
            "summary": summary, "detail": detail}


def describe(check: dict) -> str:
    """The demo's line about it."""
    head = f"demo: coil driver {check['driver']}: coil-check {check['mode']} {check['summary']}"
    if check["passed"]:
        return head
    return f"{head} ({check['detail']}); the run goes on with a driver that has NOT passed coil-check"
