"""A 2-step training run on the fixture: files written, seeded, finite losses."""

import json
import math

from conftest import FIXTURE

from glint_metric import train


def run(out, seed=0, loss="wr"):
    argv = ["--data", str(FIXTURE), "--val", str(FIXTURE), "--out", str(out), "--loss", loss]
    argv += ["--epochs", "1", "--max-steps", "2", "--batch-windows", "2", "--width", "0.125"]
    argv += ["--seed", str(seed), "--threads", "1"]
    train.main(argv)
    return json.loads((out / "history.json").read_text())


def test_two_steps_write_a_checkpoint_a_curve_and_are_seeded(tmp_path):
    a = run(tmp_path / "a")
    assert len(a["train_loss"]) == 2 and all(math.isfinite(v) for v in a["train_loss"])
    for name in ("model.pt", "loss.png", "history.json"):
        assert (tmp_path / "a" / name).stat().st_size > 0
    assert set(a["val"][0]) >= {"spearman", "pair_accuracy", "top1_correct"}
    b = run(tmp_path / "b")
    assert a["train_loss"] == b["train_loss"]
    model, ck = train.load_checkpoint(tmp_path / "a" / "model.pt")
    assert ck["loss"] == "wr" and ck["config"]["width"] == 0.125


def test_the_baseline_losses_train_too(tmp_path):
    for loss in ("rince", "triplet"):
        h = run(tmp_path / loss, loss=loss)
        assert all(math.isfinite(v) for v in h["train_loss"])
