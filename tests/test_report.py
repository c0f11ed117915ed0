"""Why a verify sample did not converge, and ``vtolpc report``: one self-contained HTML page of a folder."""

from __future__ import annotations

import base64
import json
import shutil
import subprocess
import sys
from html.parser import HTMLParser
from pathlib import Path

import numpy as np
import pytest
from PIL import Image

import vtolpc.verify.report as _report
from _cli_support import assert_one_line_error, invoke
from vtolpc.cli.verify import summary_text
from vtolpc.plots.report import NotAnOutputFolder, folder_kind, report_html
from vtolpc.plots.verify import samples_table, write_verify_plots
from vtolpc.sim.spec import Timing
from vtolpc.verify.config import VerifyConfig
from vtolpc.verify.report import REASONS, suggested_horizon
from vtolpc.verify.sampling import SPECIAL_ATTITUDES, InitialConditions, read_initial_csv

#: N = 1000 steps of 10 ms, t_hold = 2 s (H = 200 steps).
VCFG = VerifyConfig(Timing(10.0, 0.01), t_hold=2.0)


# ----------------------------------------------------------------------------- reasons
def _raw(last_violation, last_out_x, bad_step):
    """Raw chunk summaries of four samples (the other fields do not decide the reason)."""
    n = len(bad_step)
    return {
        "last_violation": np.asarray(last_violation),
        "last_out_x": np.asarray(last_out_x),
        "bad_step": np.asarray(bad_step),
        "min_b3z": np.ones(n),
        "max_z": np.zeros(n),
        "max_thrust": np.ones(n),
        "min_thrust": np.ones(n),
        "max_torque": np.ones(n),
        "final_error": np.zeros(n),
        "final_cos": np.ones(n),
    }


def test_reason_rule_from_the_last_violation():
    """N = 1000 steps of 10 ms, t_hold = 2 s (H = 200): L < 800 converged; 800 <= L < 1000 still
    settling; L = 1000 ends outside; bad_step >= 0 diverged (with its time)."""
    assert (VCFG.timing.n_steps, VCFG.timing.dt, VCFG.t_hold) == (1000, 0.01, 2.0)
    m = _report.per_sample(_raw([799, 800, 999, 1000, 300], [799, 500, 999, 1000, 300], [-1, -1, -1, -1, 412]), VCFG)
    assert list(m["reason"]) == [
        "converged",
        "not settled within the horizon",
        "not settled within the horizon",
        "settled outside the tolerance",
        "diverged at 4.12 s",
    ]
    np.testing.assert_array_equal(m["converged"], [True, False, False, False, False])
    assert _report._reason_counts(m["reason"]) == {REASONS[0]: 1, REASONS[1]: 1, REASONS[2]: 2, REASONS[3]: 1}


def test_suggested_horizon_only_when_every_failure_was_still_settling():
    only_late = {REASONS[0]: 5, REASONS[1]: 0, REASONS[2]: 3, REASONS[3]: 0}
    assert suggested_horizon(only_late, 30.0, 5.0) == 40.0  # 1.1 (30 + 5) = 38.5 -> 40
    assert suggested_horizon({**only_late, REASONS[3]: 1}, 30.0, 5.0) is None
    assert suggested_horizon({**only_late, REASONS[1]: 1}, 30.0, 5.0) is None
    assert suggested_horizon({**only_late, REASONS[2]: 0}, 30.0, 5.0) is None  # nothing failed


def test_summary_text_says_why_and_suggests_a_horizon():
    summary = {
        "samples": 4,
        "converged": 3,
        "fraction_converged": 0.75,
        "ci95": [0.3, 0.95],
        "diverged": 0,
        "settle_time_quantiles": {"p50": 10.0, "p90": 12.0, "p99": 12.0, "max": 12.0},
        "failing_indices": [2],
        "reasons": {REASONS[0]: 3, REASONS[1]: 0, REASONS[2]: 1, REASONS[3]: 0},
        "suggested_t_final": 40.0,
        "settings": {"t_final": 30.0, "t_hold": 5.0},
    }
    text = summary_text(summary, Path("out"))
    assert "why: not settled within the horizon 1" in text
    assert "try --t-final 40" in text
    assert "try --t-final" not in summary_text({**summary, "suggested_t_final": None}, Path("out"))


# ----------------------------------------------------------------------------- folders
def _verify_folder(path, n=6):
    """A finished verify folder written by the runner's report writer, with its figures (no simulation)."""
    rng = np.random.default_rng(1)
    q = np.concatenate([np.array([q for _, q in SPECIAL_ATTITUDES[:2]]), rng.normal(size=(n - 2, 4))])
    q /= np.linalg.norm(q, axis=1, keepdims=True)
    ic = InitialConditions(
        x=rng.normal(size=(n, 3)),
        v=np.zeros((n, 3)),
        q=q,
        w=np.zeros((n, 3)),
        labels=(SPECIAL_ATTITUDES[0][0], SPECIAL_ATTITUDES[1][0]) + ("",) * (n - 2),
    )
    late = 900
    raw = _raw([100, late, 1000, 200, 300, 400], [100, late, 1000, 200, 300, 400], [-1, -1, -1, -1, -1, 250])
    raw["final_error"] = rng.uniform(0, 0.1, n)
    raw["max_z"] = ic.x[:, 2] + 1.0
    m = _report.per_sample(raw, VCFG)
    manifest = {
        "scenario": "paper-case2",
        "samples": n,
        "t_final": 10.0,
        "t_hold": 2.0,
        "dt": 0.01,
        "control": "digital",
        "controllers": ["scenario"],
        "sampling": {"seed": 3, "radius": 1.0},
    }
    path.mkdir()
    (path / "manifest.json").write_text(json.dumps(manifest))
    summary = _report.write_report(path, manifest, ic, m, worst=4)
    write_verify_plots(path, {"scenario": samples_table(ic, m)})
    return summary


class _Page(HTMLParser):
    """The <img> sources, the text and the tags of a page."""

    def __init__(self):
        super().__init__()
        self.images, self.text, self.tags = [], [], []

    def handle_starttag(self, tag, attrs):
        self.tags.append(tag)
        if tag == "img":
            self.images.append(dict(attrs)["src"])

    def handle_data(self, data):
        self.text.append(data)


def _parse(text):
    page = _Page()
    page.feed(text)
    page.close()
    return page, " ".join(page.text)


def test_verify_folder_report_has_every_figure_and_the_summary(tmp_path):
    summary = _verify_folder(tmp_path / "v")
    assert summary["reasons"] == {REASONS[0]: 3, REASONS[1]: 1, REASONS[2]: 1, REASONS[3]: 1}
    assert [c["reason"] for c in summary["worst_cases"][:1]] == ["diverged at 2.5 s"]
    assert folder_kind(tmp_path / "v") == "verify"
    page, text = _parse(report_html(tmp_path / "v"))
    pngs = sorted((tmp_path / "v").glob("*.png"))
    assert len(pngs) == 3 and len(page.images) == len(pngs)
    for src, png in zip(page.images, pngs):
        assert src.startswith("data:image/png;base64,")
        assert base64.b64decode(src.split(",", 1)[1]) == png.read_bytes()
    for word in (
        "vtolpc verify paper-case2 --samples 6 --seed 3",
        f"{summary['converged']} ({summary['fraction_converged']:.4f})",
        f"[{summary['ci95'][0]:.4f}, {summary['ci95'][1]:.4f}]",
        "settled outside the tolerance",
        "diverged at 2.5 s",
    ):
        assert word in text, word
    assert "script" not in page.tags and "link" not in page.tags  # nothing outside the page


def test_samples_csv_reason_column_reads_back_and_reruns(tmp_path):
    _verify_folder(tmp_path / "v")
    lines = (tmp_path / "v" / "samples.csv").read_text().splitlines()
    header = lines[0].split(",")
    assert header[header.index("final_attitude_error_deg") + 1] == "reason"
    assert lines[2].split(",")[header.index("reason")] == "not settled within the horizon"
    assert len(read_initial_csv(tmp_path / "v" / "samples.csv")) == 6  # the reason column is ignored on re-runs


def _compare_folder(path):
    path.mkdir()
    (path / "table.csv").write_text(
        "controller,kind,scenario,status,t_5cm_s,converged\n"
        "paper,composition,paper-case1,ok,4.25,True\n"
        "lee-ac,composition,paper-case1,ok,5.5,True\n"
    )
    (path / "table.md").write_text(
        "| controller |\n|---|\n| paper |\n\nt(5 cm): time after which |x - x*| stays within 5 cm.\n"
    )
    Image.new("RGB", (40, 30), (200, 30, 30)).save(path / "paper-case1.png")


def test_compare_folder_report(tmp_path):
    _compare_folder(tmp_path / "c")
    result = invoke("report", tmp_path / "c", "--out", tmp_path / "page.html")
    assert result.exit_code == 0, result.output
    assert result.stdout.strip() == str(tmp_path / "page.html")
    page, text = _parse((tmp_path / "page.html").read_text())
    assert len(page.images) == 1 and page.images[0].startswith("data:image/png;base64,")
    assert "vtolpc compare -c paper -c lee-ac -s paper-case1" in text
    assert "4.25" in text and "5.5" in text and "time after which" in text


def test_report_of_a_folder_that_is_no_output_exits_2(tmp_path):
    assert_one_line_error(invoke("report", tmp_path), 2, str(tmp_path), "vtolpc verify", "vtolpc compare")
    assert_one_line_error(invoke("report", tmp_path / "missing"), 2, "not a folder")
    (tmp_path / "manifest.json").write_text("{}")
    (tmp_path / "summary.json").write_text("[1, 2]")
    assert_one_line_error(invoke("report", tmp_path), 2, "summary.json", "not a JSON object")
    with pytest.raises(NotAnOutputFolder):
        report_html(tmp_path / "missing")


def test_report_help_imports_no_numerical_module():
    code = (
        "import sys\nsys.argv = ['vtolpc', 'report', '--help']\nfrom vtolpc.cli.main import main\n"
        "try:\n    main()\nexcept SystemExit:\n    pass\n"
        "print(sorted(m for m in ('jax', 'equinox', 'matplotlib', 'numpy') if m in sys.modules), file=sys.stderr)\n"
    )
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert "Usage" in proc.stdout and proc.stderr.strip().splitlines()[-1] == "[]", proc.stderr


# ----------------------------------------------------------------------------- in a browser
@pytest.mark.skipif(
    shutil.which("chromium") is None, reason="chromium is not on PATH (apt-get install chromium) to render the page"
)
def test_report_renders_in_headless_chromium(tmp_path):
    _verify_folder(tmp_path / "v")
    assert invoke("report", tmp_path / "v").exit_code == 0
    shot = tmp_path / "shot.png"
    subprocess.run(
        [
            "chromium",
            "--headless",
            "--no-sandbox",
            "--disable-gpu",
            "--disable-quic",
            "--no-first-run",
            "--disable-background-networking",
            "--disable-component-update",
            "--disable-sync",
            f"--user-data-dir={tmp_path / 'profile'}",
            f"--screenshot={shot}",
            "--window-size=1200,2000",
            (tmp_path / "v" / "report.html").as_uri(),
        ],
        capture_output=True,
        timeout=120,
        check=False,
    )
    assert shot.is_file(), "chromium wrote no screenshot"
    with Image.open(shot) as im:
        assert im.size == (1200, 2000)
        pixels = np.asarray(im.convert("L"), float)
    assert pixels.std() > 10.0  # text, tables and figures: not a blank page
