"""bench/bench_shadow_depth.py runs and reports what it says (a small run: one camera, one seed, two depths)."""
from __future__ import annotations

import importlib.util
import json
from pathlib import Path

import pytest

BENCH = Path(__file__).resolve().parents[1] / "bench" / "bench_shadow_depth.py"


@pytest.fixture(scope="module")
def bench():
    spec = importlib.util.spec_from_file_location("bench_shadow_depth", BENCH)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_speckle_share_is_the_recovered_share_of_the_misses(bench):
    assert bench.speckle_share(0.8, 0.9) == pytest.approx(0.5)  # 20 % missed, 10 recovered
    assert bench.speckle_share(0.8713, 0.9561) == pytest.approx(0.659, abs=1e-3)  # the thesis's tables 5.3
    assert bench.speckle_share(0.7, 0.7) == 0.0


def test_small_run_prints_json_rows_and_deeper_shadows_lose_more(bench, capsys, tmp_path):
    figure = tmp_path / "depth.png"
    assert bench.main(["--ratios", "0.35", "4", "--cameras", "i400_ccd", "--seeds", "0", "--frames", "3",
                       "--size", "160x120", "--json", "--figure", str(figure)]) == 0
    doc = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    rows = doc["rows"]
    assert [r["direct_to_ambient"] for r in rows] == [0.35, 4.0]
    assert rows[0]["ambient_share"] == pytest.approx(1 / 1.35) and rows[1]["ambient_share"] == pytest.approx(0.2)
    for r in rows:
        for m in bench.METHODS:
            assert 0.0 <= r[m]["shadow"] <= 1.0 and 0.0 <= r[m]["object_excluding_metamers"] <= 1.0
    # the thesis's approximation: noise_limited loses far more of a deep shadow than of a light one; ours does not
    light, deep = rows
    assert light["noise_limited_131"]["shadow"] - deep["noise_limited_131"]["shadow"] > 0.1
    assert deep["shadow_likelihood"]["shadow"] > 0.9
    assert figure.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
