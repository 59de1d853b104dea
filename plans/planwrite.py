"""Writing a plan folder (the loading and validation are in :mod:`ductpaint.plans.planfile`).

The folder holds, at every instant, the old plan or the new one, whole (a writer killed at any step, a full
disk): ``arrays-<sha256[:16]>.npz`` is written beside the old arrays (never over them), then
``manifest.yaml``, which names it, replaces the old manifest in one rename; only then are the old arrays
removed. Every file goes through :func:`ductpaint.cell.atomic.write_atomic` (fsync, rename, fsync of the folder).
"""

from __future__ import annotations

import datetime as _dt
import hashlib
import io
import re
import zipfile
from pathlib import Path
from typing import Any

import numpy as np
import yaml

from ductpaint.cell.atomic import fsync_dir, write_atomic
from ductpaint.plans.planfile import FORMAT, MANIFEST, VERSION, Plan

_DUMPER = getattr(yaml, "CSafeDumper", yaml.SafeDumper)  # libyaml where built: a long plan's manifest
# the arrays of earlier plans in the folder, and what a killed writer left of its files
_LEFTOVER = re.compile(r"(arrays(-[0-9a-f]{16})?\.npz|manifest\.yaml)(\.tmp)?")


def _arrays_bytes(t: np.ndarray, q: np.ndarray, qd: np.ndarray) -> bytes:
    buf = io.BytesIO()
    # Fixed member order and no compression: the same plan gives the same bytes and checksum.
    with zipfile.ZipFile(buf, "w", compression=zipfile.ZIP_STORED) as zf:
        for name, arr in (("t", t), ("q", q), ("qd", qd)):
            info = zipfile.ZipInfo(f"{name}.npy", date_time=(1980, 1, 1, 0, 0, 0))
            member = io.BytesIO()
            np.lib.format.write_array(member, np.ascontiguousarray(arr, dtype="<f8"), allow_pickle=False)
            zf.writestr(info, member.getvalue())
    return buf.getvalue()


def save_plan(plan: Plan, folder: str | Path) -> Path:
    """Write the plan into ``folder`` (created) so that it holds the old plan or the new one at every instant:
    the arrays under their content's name first, then the manifest that names them, swapped in by a rename;
    the old plan's arrays (and ``.tmp`` files a killed writer left) are removed only after that."""
    folder = Path(folder)
    made = _make_folder(folder)
    data = _arrays_bytes(plan.t, plan.q, plan.qd)
    sha = hashlib.sha256(data).hexdigest()
    arrays = arrays_name(sha)
    manifest = {
        "format": FORMAT,
        "version": VERSION,
        "name": plan.name,
        "created": plan.created or _dt.datetime.now(_dt.UTC).isoformat(timespec="seconds"),
        "made_by": plain(plan.made_by),
        "duration_s": float(plan.t[-1]),
        "joints": [
            {
                "name": j.name,
                "kind": j.kind,
                "unit": j.unit,
                "position_min": float(j.position_min),
                "position_max": float(j.position_max),
                "velocity_max": float(j.velocity_max),
                "acceleration_max": float(j.acceleration_max),
                "jerk_max": float(j.jerk_max),
            }
            for j in plan.joints
        ],
        "arrays": {
            "file": arrays,
            "sha256": sha,
            "samples": int(plan.t.shape[0]),
        },
        "segments": [
            {
                "kind": s.kind,
                "t_start": float(s.t_start),
                "t_end": float(s.t_end),
                **({"pass": s.pass_} if s.pass_ is not None else {}),
                **({"ring": int(s.ring)} if s.ring is not None else {}),
                **({"nozzle_speed_m_s": float(s.nozzle_speed_m_s)} if s.nozzle_speed_m_s is not None else {}),
            }
            for s in plan.segments
        ],
        "gun_events": [
            {"t": float(e.t), "on": bool(e.on), "flux_l_min": float(e.flux_l_min),
             **({"ring": int(e.ring)} if e.ring is not None else {})}
            for e in plan.gun_events
        ],
        "figures": plain(plan.figures),
    }
    text = yaml.dump(manifest, Dumper=_DUMPER, sort_keys=False, width=110).encode()
    swap_in(folder, made, (arrays, data), (MANIFEST, text), _LEFTOVER)
    return folder


def swap_in(folder: Path, made: bool, arrays: tuple[str, bytes], manifest: tuple[str, bytes],
            leftover: re.Pattern[str]) -> None:
    """Write a plan-like folder so that it holds the old content or the new at every instant: the arrays under
    their content's name, then the manifest that names them (the swap: one rename), then what ``leftover``
    matches besides the two (older arrays, the .tmp a killed writer left) removed; the folder fsynced, and
    its parent when the folder was ``made`` here."""
    write_atomic(folder / arrays[0], arrays[1])
    write_atomic(folder / manifest[0], manifest[1])  # from here on the folder holds the new content
    for old in folder.iterdir():
        if old.name not in (arrays[0], manifest[0]) and leftover.fullmatch(old.name):
            old.unlink(missing_ok=True)
    fsync_dir(folder)
    if made:
        fsync_dir(folder.parent)


def arrays_name(sha256: str) -> str:
    """The arrays' file name: named by their content, so a new plan's arrays never overwrite the old ones."""
    return f"arrays-{sha256[:16]}.npz"


def arrays_path(folder: str | Path) -> Path:
    """The arrays file the manifest of a plan folder names (for a checksum or a test; load with load_plan)."""
    manifest = yaml.safe_load((Path(folder) / MANIFEST).read_text(encoding="utf-8"))
    return Path(folder) / manifest["arrays"]["file"]


def _make_folder(folder: Path) -> bool:
    """Create ``folder`` (and its parents); True when it was created (its parent then needs an fsync)."""
    if folder.is_dir():
        return False
    folder.mkdir(parents=True, exist_ok=True)
    return True


def plain(value: Any) -> Any:
    """numpy scalars and arrays to plain YAML types."""
    if isinstance(value, dict):
        return {str(k): plain(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [plain(v) for v in value]
    if isinstance(value, np.ndarray):
        return plain(value.tolist())
    if isinstance(value, np.generic):
        return value.item()
    if isinstance(value, Path):
        return str(value)
    return value


