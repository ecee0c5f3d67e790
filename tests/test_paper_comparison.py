"""End-to-end test of ``scripts/paper_comparison.py --quick`` (tiny budgets: about 40 s on
the idle 2-core machine, 25 s of CPU; the timeouts are generous because the machine is
shared).

Checks that the defaults are the papers' published budgets, that the quick run spends the
budget it records, that the page has every table and states its budget, wall time, seeds
and the command that regenerates it, that the published numbers on it are those of
``scripts/_paper_tables.py`` and that the computed numbers on it are those of the run's JSON
(the page is a pure function of the JSON: re-rendering it gives the same text).
"""

from __future__ import annotations

import importlib.util
import json
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


def _load(name: str):
    path = ROOT / "scripts" / f"{name}.py"
    spec = importlib.util.spec_from_file_location(name, path)
    mod = importlib.util.module_from_spec(spec)
    sys.modules[name] = mod
    spec.loader.exec_module(mod)
    return mod


@pytest.fixture(scope="module")
def quick_run(tmp_path_factory):
    """Run the --quick path once into a temporary directory."""
    pc = _load("paper_comparison")
    out = tmp_path_factory.mktemp("pc")
    assert pc.main(["--quick", "--out-dir", str(out)]) == 0
    md = (out / "paper-comparison.md").read_text()
    data = json.loads((out / "paper-comparison.json").read_text())
    return pc, out, md, data


def test_defaults_are_the_published_budgets():
    """One command without options regenerates the published-budget page (000_ Tables 3-4:
    20 x 150; 001_ Table 4: 40 x 400; Table 7: 10 runs)."""
    pc = sys.modules.get("paper_comparison") or _load("paper_comparison")
    a = pc.parse_args([])
    assert (a.rax_population, a.rax_iterations) == (20, 150)
    assert (a.lle_population, a.lle_iterations, a.table5_iterations) == (40, 400, 400)
    assert a.runs == 10 and not a.quick
    assert a.out_dir == ROOT / "docs"


@pytest.mark.timeout(600)
def test_quick_run_spends_the_budget_it_records(quick_run):
    _, _, md, data = quick_run
    s = data["settings"]
    assert s["quick"] and s["runs"] == 2 and s["lle_population"] == 6
    # Table 7: every algorithm ran `runs` times with seeds seed + r, each run at most
    # population x (iterations + 1) evaluations and one history entry per iteration
    for v in data["lle_table7"].values():
        for a in v["algorithms"].values():
            assert [r["seed"] for r in a["runs"]] == [s["seed"] + r for r in range(s["runs"])]
            for r in a["runs"]:
                assert 0 < r["nfev"] <= s["lle_population"] * (s["lle_iterations"] + 1)
                assert len(r["history"]) == s["lle_iterations"]
                h = [c for c in r["history"] if c is not None]
                assert all(b <= a_ for a_, b in zip(h[:-1], h[1:], strict=True))  # never rises
                assert r["improved"] == (h[0] > h[-1])
    total = sum(r["nfev"] for v in data["lle_table7"].values()
                for a in v["algorithms"].values() for r in a["runs"])
    assert data["nfev"]["LLE Table 7"] == total
    # the page states the budget, the wall time, the seeds and the command
    assert f"{s['lle_population']} × {s['lle_iterations']}, {s['runs']} runs" in md
    assert f"wall time {data['wall_time']:.0f} s" in md
    assert f"seed {s['seed']} + r" in md
    assert "`nice -n 19 .venv/bin/python scripts/paper_comparison.py --quick" in md
    assert "**Reduced budget.**" in md
    assert data["source"]["commit"] and len(data["source"]["commit"]) == 40


@pytest.mark.timeout(600)
def test_page_has_every_table(quick_run):
    _, out, md, _ = quick_run
    for heading in ("## Settings of this run", "### Ziegler-Nichols", "### Table 8, j1",
                    "### Table 8, j2", "### Table 5: step responses",
                    "### Table 7: BBO-C, BBO-C-α and ABBO", "### 80 % convergence iterations",
                    "### Table 8: the published gains on our model",
                    "### Why the RAX-1 numbers differ", "### Why the LLE numbers differ",
                    "with our saturation |u| ≤ 10 and without it",
                    "## Garbled, missing or ambiguous cells"):
        assert heading in md, heading
    assert "Quick mode" in md
    assert "no Ku" in md
    for name in ("pc_rax1_steps.png", "pc_lle_table5_steps.png", "pc_lle_table7_ae.png",
                 "pc_lle_convergence_hip.png", "pc_lle_convergence_knee.png",
                 "pc_lle_gait.png"):
        assert (out / "figures" / name).stat().st_size > 1000
        assert f"figures/{name}" in md


@pytest.mark.timeout(600)
def test_numbers_come_from_the_run(quick_run):
    pc, out, md, data = quick_run
    # the page is a pure function of the JSON
    figs = [p.name for p in (out / "figures").glob("*.png")]
    assert pc.render(data, figs) == md
    # computed numbers on the page are those of the JSON
    for j in ("j1", "j2"):
        for key, row in data["rax1"][j]["ours"].items():
            assert pc.fmt(row["metrics"]["cost"]) in md, (j, key)
            assert pc.fmt(row["metrics"]["ms"]) in md, (j, key)
    for joint, rows in data["lle_table5"].items():
        for algo, row in rows.items():
            assert pc.fmt(row["metrics"]["overshoot"]) in md, (joint, algo)
            assert pc.fmt(row["cost"]) in md, (joint, algo)
    for v in data["lle_table7"].values():
        for s in v["algorithms"].values():
            assert f"{pc.fmt(s['ae']['mean'])} ± {pc._sd(s['ae'])}" in md
        for p in v["anova_p_ae"].values():
            assert pc.fmt(p, 3) in md
    # the paper's RAX-1 gains on our model, with and without saturation
    for j in ("j1", "j2"):
        for key, row in data["rax1"][j]["paper_gains_unsaturated"].items():
            assert pc.fmt(row["metrics"]["rise_time"]) in md, (j, key)
    assert data["nfev"]["LLE Table 7"] > 0


def test_published_numbers_on_the_page(quick_run):
    _, _, md, _ = quick_run
    tables = sys.modules.get("_paper_tables") or _load("_paper_tables")
    for joint, v in tables.LLE_TABLE7.items():
        assert tables_fmt(v["abbo"]) in md, joint
    for joint, v in tables.LLE_TABLE5.items():
        assert tables_fmt(v["ga"][1]) in md, joint
    assert "0.633, 3.8251, 6.9418, 38.6768" in md


def tables_fmt(v: float) -> str:
    """Published values are printed with 4 significant digits."""
    return f"{v:.4g}"
