"""Helpers of the saved-run tests: rewrite a saved folder's trials.npz (format 1 copies, replaced members)."""

from __future__ import annotations

import json
import zipfile
from pathlib import Path

import numpy as np

from pdtilc_pin.results import _trial_shapes, decode_array


def as_format_1(folder: Path) -> Path:
    """Rewrite a saved folder in format 1 (raw float64 members): the raw reader's checks are tested on it."""
    doc = json.loads((folder / "metrics.json").read_text())
    if doc.get("format") == 1:
        return folder
    meta = doc["meta"]
    samples, n = int(round(meta["duration"] / meta["dt"])) + 1, len(meta["joint_names"])
    shapes = _trial_shapes(samples, n)
    with np.load(folder / "trials.npz") as npz:
        arrays = {k: decode_array(npz[k], shapes.get(k.split("_", 1)[1], (samples, n))) for k in npz.files}
    np.savez(folder / "trials.npz", **arrays)
    doc["format"] = 1
    doc.pop("arrays", None)
    (folder / "metrics.json").write_text(json.dumps(doc))
    return folder


def replace_member(folder: Path, key: str, data: bytes | None = None, *, array: np.ndarray | None = None) -> None:
    """Rewrite trials.npz with ``key`` replaced by raw ``data`` (or ``array``), deflate-compressed."""
    path = folder / "trials.npz"
    with np.load(path) as npz:
        arrays = {k: npz[k] for k in npz.files}
    with zipfile.ZipFile(path, "w", compression=zipfile.ZIP_DEFLATED) as zf:
        for k, value in arrays.items():
            if k != key:
                with zf.open(f"{k}.npy", "w") as fh:
                    np.lib.format.write_array(fh, value)
        with zf.open(f"{key}.npy", "w", force_zip64=True) as fh:
            if array is not None:
                np.lib.format.write_array(fh, array)
            else:
                assert data is not None
                fh.write(data)
