import json
import subprocess
import sys
from pathlib import Path

import pytest

from swarmd.cli.main import main
from swarmd.cli.science import run_demo
from swarmd.law import SpacingLaw
from swarmd.science.coverage import CoverageModel

REPO = Path(__file__).resolve().parents[3]
PNG_MAGIC = b"\x89PNG\r\n\x1a\n"
OPTIMIZE_FIELDS = {"positions", "coverage_m2", "spacing_mean_m", "spacing_std_m", "downwind_spread_m",
                   "evaluations", "seconds"}
SMALL = ["--region", "20,20"]


def _run(capsys, argv):
    rc = main(argv)
    out, err = capsys.readouterr()
    return rc, out, err


def test_optimize_json_contract(capsys):
    rc, out, _ = _run(capsys, ["optimize", "--sensors", "5", "--wind", "1", "--json"])
    assert rc == 0
    data = json.loads(out)
    assert OPTIMIZE_FIELDS <= set(data)
    assert len(data["positions"]) == 5 and all(len(p) == 2 for p in data["positions"])
    assert data["downwind_spread_m"] == 0.0 and data["spacing_mean_m"] > 0
    m = CoverageModel(1.0, "E-F")
    assert m.coverage_m2(data["positions"]) == pytest.approx(data["coverage_m2"])
    assert data["seconds"] < 10


def test_optimize_free_and_plot(capsys, tmp_path):
    png = tmp_path / "free.png"
    rc, out, _ = _run(capsys, ["optimize", "--sensors", "3", "--wind", "2", "--free", "--starts", "2", "--seed", "4",
                               "--stability", "C", *SMALL, "--json", "--plot", str(png)])
    assert rc == 0
    data = json.loads(out)
    assert OPTIMIZE_FIELDS <= set(data) and data["method"] == "global"
    assert png.read_bytes()[:8] == PNG_MAGIC


def test_coverage_json_and_plot(capsys, tmp_path):
    png = tmp_path / "cov.png"
    rc, out, _ = _run(capsys, ["coverage", "--positions", "19.5,9", "19.5,10.2", "--wind", "0.5",
                               "--stability", "A-B", *SMALL, "--json", "--plot", str(png)])
    assert rc == 0
    data = json.loads(out)
    m = CoverageModel(0.5, "A-B", region_m=(20, 20))
    assert data["coverage_m2"] == pytest.approx(m.coverage_m2([[19.5, 9], [19.5, 10.2]]))
    assert data["coverage_m2"] > 0
    assert png.read_bytes()[:8] == PNG_MAGIC
    rc, out, _ = _run(capsys, ["coverage", "--positions", "19.5,9", "--wind", "0.5", "--stability", "A-B", *SMALL])
    assert rc == 0 and out.startswith("coverage_m2 ")


def test_plot_coverage(capsys, tmp_path):
    png = tmp_path / "map.png"
    rc, out, _ = _run(capsys, ["plot", "coverage", "--sensors", "4", "--wind", "1", *SMALL, "--out", str(png)])
    assert rc == 0 and "wrote" in out
    assert png.read_bytes()[:8] == PNG_MAGIC


def test_fit_law_small_sweep(capsys, tmp_path):
    law_path, png, recs = tmp_path / "law.json", tmp_path / "law.png", tmp_path / "recs.json"
    rc, out, _ = _run(capsys, ["fit-law", "--winds", "0.2,0.5", "1", "2,4", "--sensors", "3-4", "--stability", "E-F",
                               "A-B", "--region", "20,20", "--quiet", "--json", "--out", str(law_path),
                               "--plot", str(png), "--records", str(recs)])
    assert rc == 0
    summary = json.loads(out)
    law = SpacingLaw.load(law_path)
    assert summary["a"] == pytest.approx(law.a) and summary["mse_m2"] == pytest.approx(law.mse_m2)
    assert summary["optima"] == 5 * 2 * 2 == len(json.loads(recs.read_text()))
    assert law.d1(0.2) > law.d1(4.0) > 0
    assert png.read_bytes()[:8] == PNG_MAGIC


@pytest.mark.parametrize("argv,needle", [
    (["optimize", "--sensors", "5", "--wind", "-1"], "--wind='-1'"),
    (["optimize", "--sensors", "5", "--wind", "0"], "--wind='0'"),
    (["optimize", "--sensors", "5", "--wind", "fast"], "--wind='fast'"),
    (["optimize", "--sensors", "0", "--wind", "1"], "--sensors='0'"),
    (["optimize", "--sensors", "three", "--wind", "1"], "--sensors='three'"),
    (["optimize", "--sensors", "3", "--wind", "1", "--stability", "Z"], "--stability='Z'"),
    (["optimize", "--sensors", "3", "--wind", "1", "--region", "50"], "--region='50'"),
    (["optimize", "--sensors", "3", "--wind", "1", "--cell", "0.3"], "--cell='0.3'"),
    (["optimize", "--sensors", "3", "--wind", "1", "--sth", "1.2"], "--sth='1.2'"),
    (["optimize", "--sensors", "3", "--wind", "1", "--k", "-5"], "--k='-5'"),
    (["coverage", "--positions", "60,10", "--wind", "1"], "--positions='60,10'"),
    (["coverage", "--positions", "10;10", "--wind", "1"], "--positions='10;10'"),
    (["coverage", "--positions", "1,2,3", "--wind", "1"], "--positions='1,2,3'"),
    (["coverage", "--positions", "a,b", "--wind", "1"], "--positions='a,b'"),
    (["coverage", "--positions", "10,10", "--wind", "-2"], "--wind='-2'"),
    (["fit-law", "--sensors", "1", "--out", "x.json"], "--sensors='1'"),
    (["fit-law", "--winds", "0.5,1,2", "--out", "x.json"], "--winds="),
    (["fit-law", "--winds", "0.5,-1,2,4", "--out", "x.json"], "--winds='-1'"),
    (["fit-law", "--stability", "E-F", "Q", "--out", "x.json"], "--stability='Q'"),
    (["plot", "coverage", "--wind", "1", "--out", "x.png"], "--positions"),
])
def test_bad_arguments_exit_nonzero_with_one_line(capsys, argv, needle):
    rc, out, err = _run(capsys, argv)
    assert rc == 2
    assert out == ""
    lines = err.strip().splitlines()
    assert len(lines) == 1, err
    assert needle in lines[0]


def test_cli_as_a_subprocess():
    ok = subprocess.run([sys.executable, "-m", "swarmd.cli.main", "optimize", "--sensors", "5", "--wind", "1", "--json"],
                        capture_output=True, text=True, cwd=REPO, timeout=60)
    assert ok.returncode == 0, ok.stderr
    assert OPTIMIZE_FIELDS <= set(json.loads(ok.stdout))
    bad = subprocess.run([sys.executable, "-m", "swarmd.cli.main", "coverage", "--positions", "1,x", "--wind", "1"],
                         capture_output=True, text=True, cwd=REPO, timeout=60)
    assert bad.returncode == 2
    assert bad.stderr.strip() == "swarm coverage: error: --positions='1,x': must be two numbers separated by a comma, like 12.5,30"


def test_run_demo(tmp_path, capsys):
    result = run_demo(tmp_path / "demo")
    for name in ("coverage.png", "law.png", "science.json"):
        assert (tmp_path / "demo" / name).stat().st_size > 0
    saved = json.loads((tmp_path / "demo" / "science.json").read_text())
    assert saved["line_5_sensors_1mps"]["coverage_m2"] == result["line_5_sensors_1mps"]["coverage_m2"] > 0
    assert result["seconds"] < 60
    assert "science demo" in capsys.readouterr().out
