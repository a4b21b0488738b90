"""scripts/sensitivity.py: the variants reach the evaluation, the verdict column, the CLI."""

from __future__ import annotations

import importlib.util
import json

import pytest


def _cell(cs: float, cs_130: float) -> dict:
    return {"cs": {"mean": cs}, "cs_130": {"mean": cs_130}, "completed": 10}


def _fake_report(order: tuple[float, float, float]) -> dict:
    """A report whose FC / PO / PW overall means are ``order``; the pastes read the same."""
    cells = {}
    for method, cs in zip(("fc", "po", "push_wiper"), order, strict=True):
        for material in ("ketchup", "peanut_butter", "overall"):
            cells[f"{method}/{material}/avg"] = _cell(cs, cs - 1.0)
    return {"summary": {"main": cells}}


def test_run_passes_each_variant_and_the_planner_to_the_evaluation(
    load_script, monkeypatch, tmp_path
):
    sens = load_script("sensitivity")
    ckpt = tmp_path / "ckpt"
    ckpt.mkdir()
    (ckpt / "config.json").write_text("{}")
    import pushwiper.evaluation as evaluation

    seen = []

    def fake_evaluate(cfg, store, progress):
        seen.append(cfg)
        return _fake_report((10.0, 50.0, 70.0))

    monkeypatch.setattr(evaluation, "evaluate", fake_evaluate)
    variants = sens.VARIANTS[:2] + sens.VARIANTS[-1:]
    rows = sens.run(3, 1, 7301, variants, push_wiper="policy_guard", checkpoint=str(ckpt))
    assert [r["variant"] for r in rows] == ["default", "tau_y x0.5", "face carry off"]
    assert [c.sim_overrides for c in seen] == [(), (), (("face_carry", False),)]
    assert [c.material_scales for c in seen] == [(), (("yield_stress_pa", 0.5),), ()]
    assert {(c.push_wiper, c.checkpoint, c.trials, c.seed, c.tables) for c in seen} == {
        ("policy_guard", str(ckpt.resolve()), 3, 7301, ("main",))
    }
    assert rows[0]["cells"]["po/overall"] == {"cs": 50.0, "cs_130": 49.0, "completed": 10}


@pytest.mark.parametrize(
    ("order", "verdict"),
    [((10.0, 50.0, 70.0), "yes"), ((10.0, 70.0, 50.0), "no"), ((60.0, 50.0, 70.0), "no")],
)
def test_markdown_verdict_is_the_strict_ordering(load_script, order, verdict):
    sens = load_script("sensitivity")
    cells = _fake_report(order)["summary"]["main"]
    row = {
        "variant": "v",
        "cells": {
            f"{m}/{mat}": {"cs": cells[f"{m}/{mat}/avg"]["cs"]["mean"], "cs_130": 0.0}
            for m in sens.METHODS
            for mat in ("ketchup", "peanut_butter", "overall")
        },
    }
    md = sens.markdown([row], 4, 7301, "policy_proxy")
    assert md.splitlines()[-1].endswith(f"| {verdict} |")
    assert "`policy_proxy` planner" in md
    assert "the shipped policy" in sens.markdown([row], 4, 7301)


def test_main_writes_both_files_and_refuses_unknown_names(load_script, monkeypatch, tmp_path):
    sens = load_script("sensitivity")
    import pushwiper.evaluation as evaluation

    monkeypatch.setattr(
        evaluation, "evaluate", lambda cfg, store, progress: _fake_report((1.0, 2.0, 3.0))
    )
    out = tmp_path / "sens"
    assert sens.main(["--only", "default", "--output_dir", str(out), "--jobs", "1"]) == 0
    meta = json.loads((out / "sensitivity.json").read_text())
    assert (meta["push_wiper"], meta["checkpoint"], len(meta["rows"])) == ("policy", None, 1)
    assert (out / "sensitivity.md").read_text().splitlines()[-1].endswith("| yes |")
    if importlib.util.find_spec("matplotlib") is not None:
        assert (out / "sensitivity.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    with pytest.raises(SystemExit):
        sens.main(["--only", "no such variant", "--output_dir", str(out)])
    with pytest.raises(SystemExit):
        sens.main(["--push_wiper", "nonsense", "--output_dir", str(out)])
