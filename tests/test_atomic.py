"""thesislib.atomic: all-or-nothing writes (the contract every checkpoint and cache relies on)."""
from __future__ import annotations

import json
import os
import stat

import numpy as np
import pytest
import torch

from thesislib import atomic


def _listing(folder):
    return sorted(p.name for p in folder.iterdir())


def test_write_bytes_replaces_contents_and_leaves_no_temporary(tmp_path):
    target = tmp_path / "sub" / "f.bin"  # the folder is created
    atomic.write_bytes(target, b"old")
    atomic.write_bytes(target, b"new contents")
    assert target.read_bytes() == b"new contents"
    assert _listing(target.parent) == ["f.bin"]
    assert stat.S_IMODE(os.stat(target).st_mode) == 0o644


def test_failed_writer_keeps_old_file_and_removes_temporary(tmp_path):
    target = tmp_path / "ck.pt"
    atomic.write_bytes(target, b"epoch 3")
    with pytest.raises(RuntimeError, match="killed"):
        with atomic.atomic_path(target) as tmp:
            tmp.write_bytes(b"half of epoch 4")
            raise RuntimeError("killed mid-write")
    assert target.read_bytes() == b"epoch 3"
    assert _listing(tmp_path) == ["ck.pt"]


def test_unserialisable_json_writes_nothing(tmp_path):
    target = tmp_path / "r.json"
    with pytest.raises(TypeError):
        atomic.write_json(target, {"x": object()})
    assert _listing(tmp_path) == []


def test_round_trips(tmp_path):
    obj = {"b": [1, 2.5], "a": "x"}
    atomic.write_json(tmp_path / "r.json", obj, sort_keys=True)
    text = (tmp_path / "r.json").read_text()
    assert json.loads(text) == obj and text.endswith("\n") and text.index('"a"') < text.index('"b"')
    atomic.write_text(tmp_path / "t.md", "π ≈ 3.14\n")
    assert (tmp_path / "t.md").read_text(encoding="utf-8") == "π ≈ 3.14\n"
    state = {"w": torch.arange(6.0).reshape(2, 3), "epoch": 7}
    atomic.save_torch(state, tmp_path / "s.pt")
    back = torch.load(tmp_path / "s.pt", weights_only=True)
    assert back["epoch"] == 7 and torch.equal(back["w"], state["w"])
    with atomic.atomic_path(tmp_path / "a.npy") as tmp:
        with open(tmp, "wb") as fh:  # np.save(str) would append ".npy" to the name
            np.save(fh, np.arange(4))
    assert np.load(tmp_path / "a.npy").tolist() == [0, 1, 2, 3]


def test_bad_payload_types_are_named():
    with pytest.raises(TypeError, match="payload must be bytes"):
        atomic.write_bytes("unused", "text")
    with pytest.raises(TypeError, match="text must be a str"):
        atomic.write_text("unused", b"bytes")
