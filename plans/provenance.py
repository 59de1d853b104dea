"""What made a plan, as plain data in its ``made_by``, and rebuilding duct, process and robot from it.

``ductpaint plan`` records (:func:`made_by`): the duct file (path, sha256 and its YAML text, so a plan copied
to another machine still carries its duct), every process parameter, the design film and ring pitch of the
task plan, and the robot model (URDF file name and sha256, the boom base's ``behind_m``).
``ductpaint report`` rebuilds the duct, process and robot from that (:func:`rebuild`) to predict the
coating of an executed run.
"""

from __future__ import annotations

import dataclasses
import hashlib
import math
from pathlib import Path
from typing import Any

import yaml

from ductpaint.plans.duct import Duct, parse_duct
from ductpaint.plans.errors import PlanError
from ductpaint.plans.process import Process

MADE_BY_VERSION = 1


def sha256_file(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


def process_data(process: Process) -> dict[str, Any]:
    """Every parameter of ``process`` as plain data (tuples as lists; without its source path)."""
    out = {}
    for f in dataclasses.fields(process):
        if f.name == "source":
            continue
        v = getattr(process, f.name)
        out[f.name] = list(v) if isinstance(v, tuple) else v
    return out


def process_from_data(data: dict[str, Any]) -> Process:
    names = {f.name for f in dataclasses.fields(Process)} - {"source"}
    unknown = set(data) - names
    if unknown:
        raise PlanError(f"made_by.process.parameters: unknown parameters {', '.join(sorted(unknown))} "
                        "(a plan made by a newer ductpaint?)")
    kw = {k: tuple(v) if isinstance(v, list) else v for k, v in data.items()}
    return Process(**kw)


def made_by(duct: Duct, process: Process, tasks, robot=None, behind_m: float | None = None,
            cell_path: str | Path | None = None) -> dict[str, Any]:
    """The ``made_by`` record of a plan planned for ``duct`` with ``process`` (``tasks``: its TaskPlan)."""
    rec: dict[str, Any] = {"tool": "ductpaint plan", "made_by_version": MADE_BY_VERSION}
    src = Path(duct.source) if duct.source else None
    duct_rec: dict[str, Any] = {"name": duct.name, "path": str(src) if src else None}
    if src is not None and src.is_file():
        text = src.read_text(encoding="utf-8")
        duct_rec["sha256"] = hashlib.sha256(text.encode("utf-8")).hexdigest()
        duct_rec["yaml"] = text
    rec["duct"] = duct_rec
    if cell_path is not None:
        rec["cell"] = str(Path(cell_path).resolve())
    rec["process"] = {"path": str(process.source) if process.source else None,
                      **({"sha256": sha256_file(Path(process.source))} if process.source else {}),
                      "parameters": process_data(process)}
    rec["design_film_m"] = float(tasks.design_thickness_m())
    rec["pitch_m"] = float(tasks.pitch_m)
    if robot is not None:
        urdf = Path(robot.urdf)
        rec["robot"] = {"urdf": urdf.name, "sha256": sha256_file(urdf) if urdf.is_file() else None,
                        "behind_m": float(behind_m) if behind_m is not None else None}
    return rec


def rebuild(rec: dict[str, Any]):
    """(duct, process, robot, design_m, notes) from a plan's ``made_by``; raises PlanError naming what is
    missing. ``notes`` lists differences a reader should know (a URDF that changed since planning)."""
    from ductpaint.plans.robot import BOOM_BEHIND_INLET_M, URDF, load_robot

    notes: list[str] = []
    d = rec.get("duct")
    p = rec.get("process")
    if not isinstance(d, dict) or not isinstance(p, dict) or not isinstance(p.get("parameters"), dict):
        raise PlanError("the plan does not record the duct and process it was planned for (made_by.duct, "
                        "made_by.process.parameters): a synthetic plan, or one made before ductpaint recorded "
                        "them")
    process = process_from_data(p["parameters"])
    text = d.get("yaml")
    where = d.get("path") or "made_by.duct"
    if text is None:
        path = Path(d.get("path") or "")
        if not path.is_file():
            raise PlanError(f"the plan's duct file {where} is not on this machine and the plan carries no copy")
        text = path.read_text(encoding="utf-8")
        if d.get("sha256") and hashlib.sha256(text.encode()).hexdigest() != d["sha256"]:
            raise PlanError(f"the duct file {where} changed since the plan was made (sha256 differs)")
    duct = parse_duct(yaml.safe_load(text), str(where), process.standoff_m)
    r = rec.get("robot") or {}
    if r.get("urdf") and r["urdf"] != URDF.name:
        notes.append(f"the plan was made with robot {r['urdf']}, this build has {URDF.name}")
    elif r.get("sha256") and r["sha256"] != sha256_file(URDF):
        notes.append(f"robot model {URDF.name} changed since the plan was made (sha256 differs)")
    behind = r.get("behind_m")
    if behind is None:
        behind = BOOM_BEHIND_INLET_M
        notes.append(f"the plan records no boom base placement: assumed behind_m = {behind:g} m")
    robot = load_robot(duct, behind_m=float(behind), hose_limit_deg=math.degrees(process.hose_limit_rad))
    design = rec.get("design_film_m")
    if design is None:
        raise PlanError("the plan records no design film (made_by.design_film_m)")
    return duct, process, robot, float(design), notes


def stamp(plan, rec: dict):
    """The plan with what made it (duct, process, robot: see ductpaint.plans.provenance) merged into its made_by,
    so that ``ductpaint report`` can predict the coating of a run of it."""
    from ductpaint.plans.robot import BOOM_BEHIND_INLET_M, URDF

    planner = dict(plan.made_by or {})
    behind = (planner.get("settings") or {}).get("boom_behind_inlet_m", BOOM_BEHIND_INLET_M)
    urdf = URDF.with_name(planner["robot"]) if isinstance(planner.get("robot"), str) else URDF
    robot = {"urdf": urdf.name, "sha256": sha256_file(urdf) if urdf.is_file() else None,
             "behind_m": float(behind)}
    return dataclasses.replace(plan, made_by={**planner, **rec, "robot": robot})
