"""flawforge.Recipe: validate, sample, generate, errors, the GIL."""

import json
import os
import pickle
import sqlite3
import threading

import numpy as np
import pytest

import flawforge


def test_validate_reports_the_plan(surface_recipe_text):
    r = flawforge.Recipe(surface_recipe_text)
    v = r.validate()
    assert v["generator"] == "surface"
    assert v["count"] == 6 and len(r) == 6 and r.seed == 11
    assert v["patches"] is True and v["patch_size"] == 32
    assert "built-in" in v["about"]


def test_overrides_and_a_recipe_file(tmp_path, surface_recipe_text):
    path = tmp_path / "r.yaml"
    path.write_text(surface_recipe_text)
    r = flawforge.Recipe(path, count=3, seed=5)
    assert (r.count, r.seed) == (3, 5)
    assert r.path == str(path)


def test_sample_is_deterministic_and_consistent(surface_recipe_text):
    r = flawforge.Recipe(surface_recipe_text)
    a, b = r.sample(2, linear=True), r.sample(2)
    assert np.array_equal(a["image"], b["image"])
    assert a["record"] == b["record"]
    assert a["image"].shape == (96, 128, 3) and a["image"].dtype == np.uint8
    assert a["linear"].dtype == np.float32 and a["linear"].shape == (96, 128, 3)
    assert "linear" not in b
    assert a["split"] == r.split_of(2)
    # One mask per defect record; the union mask is their union.
    assert len(a["masks"]) == len(a["record"]["defects"])
    union = np.zeros((96, 128), np.uint8)
    for m in a["masks"]:
        union |= m
    assert np.array_equal(union, a["mask"])
    assert a["label"] == ("NG" if a["masks"] else "OK")
    # Some sample of the recipe differs from sample 2.
    assert any(not np.array_equal(r.sample(i)["image"], a["image"]) for i in (0, 1, 3))


def test_sample_index_out_of_range(surface_recipe_text):
    r = flawforge.Recipe(surface_recipe_text)
    with pytest.raises(IndexError):
        r.sample(6)
    with pytest.raises(IndexError):
        r.sample(-1)


def test_indices_partition_the_samples(surface_recipe_text):
    r = flawforge.Recipe(surface_recipe_text, count=40)
    train, val, test = r.indices("train"), r.indices("val"), r.indices("test")
    assert sorted(train + val + test) == list(range(40))
    assert val and train and not test
    with pytest.raises(flawforge.Error):
        r.indices("everything")


def test_generate_writes_what_sample_returns(tmp_path, surface_recipe_text):
    r = flawforge.Recipe(surface_recipe_text)
    seen = []
    out = tmp_path / "out"
    result = r.generate(out, threads=2, progress=lambda done, total: seen.append((done, total)))
    assert result == {"generated": 6, "reused": 0, "total": 6, "already_complete": False}
    assert sorted(d for d, _ in seen) == list(range(1, 7)) and {t for _, t in seen} == {6}
    with sqlite3.connect(out / "manifest.sqlite") as db:
        rows = dict(db.execute("SELECT sample_index, record FROM samples"))
    assert len(rows) == 6
    for i in range(6):
        s = r.sample(i)
        written = json.loads(rows[i])
        expected = dict(s["record"])
        # The record of a sample in memory is the manifest's, less the files.
        for key in ("files",):
            written.pop(key, None)
            expected.pop(key, None)
        assert written == expected
        image = flawforge.read_image(out / s["record"]["image"])
        assert np.array_equal(image, s["image"])
    # Again into the same folder: a clear error, and the dataset is kept.
    with pytest.raises(flawforge.Error) as e:
        r.generate(out)
    assert e.value.where == str(out)
    assert "already holds a dataset" in e.value.what and e.value.fix
    assert (out / "manifest.sqlite").exists()
    # --resume of a finished run does nothing.
    assert r.generate(out, resume=True)["already_complete"] is True


def test_shards_and_resume(tmp_path, surface_recipe_text):
    r = flawforge.Recipe(surface_recipe_text)
    a = r.generate(tmp_path / "s0", shard=(0, 2), threads=1)
    b = r.generate(tmp_path / "s1", shard=(1, 2), threads=1)
    assert a["total"] + b["total"] == 6
    with pytest.raises(flawforge.Error) as e:
        r.generate(tmp_path / "bad", shard=(2, 2))
    assert e.value.field == "shard"


def test_bad_recipe_text_says_where_and_how(tmp_path):
    with pytest.raises(flawforge.Error) as e:
        flawforge.Recipe("version: 1\ngenerator: surfce\n", base_dir=str(tmp_path))
    err = e.value
    assert "surfce" in err.what and "surface" in (err.what + err.fix)
    assert err.where.startswith(os.path.join(str(tmp_path), "<recipe text>"))
    assert str(err).startswith("error: ")
    with pytest.raises(flawforge.Error) as e:
        flawforge.Recipe(tmp_path / "missing.yaml")
    assert "no such recipe file" in e.value.what


def test_a_callback_that_raises_stops_the_run(tmp_path, surface_recipe_text):
    r = flawforge.Recipe(surface_recipe_text)

    def stop(done, total):
        raise KeyboardInterrupt("stop")

    with pytest.raises(KeyboardInterrupt):
        r.generate(tmp_path / "out", threads=1, progress=stop)
    # What was committed before the stop is resumed, not remade.
    resumed = r.generate(tmp_path / "out", resume=True)
    assert resumed["reused"] >= 1 and resumed["reused"] + resumed["generated"] == 6


def test_pickle_round_trip(surface_recipe_text):
    r = flawforge.Recipe(surface_recipe_text, count=4)
    q = pickle.loads(pickle.dumps(r))
    assert q.count == 4
    assert np.array_equal(q.sample(3)["image"], r.sample(3)["image"])


def test_sample_releases_the_gil(surface_recipe_text):
    big = surface_recipe_text.replace("width: 128, height: 96", "width: 1024, height: 1024")
    r = flawforge.Recipe(big)
    done = threading.Event()

    def work():
        for i in range(3):
            r.sample(i)
        done.set()

    t = threading.Thread(target=work)
    t.start()
    spins = 0
    while not done.is_set():
        spins += 1
    t.join()
    # With the GIL held through each sample, this loop could not have run
    # while the worker was inside C++.
    assert spins > 10000
