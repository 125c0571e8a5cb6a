"""The ``learned`` controller: learned-pose reuse (thesis §6.1.1), made safe and persistent.

After a hole converges, the commanded pose that put the tool on target is learned;
the next time the same hole is done (the next round, or a later run with the same
file) the robot is sent straight to it, so the correction starts almost on target.
Feedback is delegated to an ``inner`` controller (deadbeat by default, or pid, ...),
which still verifies and corrects every round.

What is stored (see :mod:`dpc_controllers.learned_store` for the file):

- fixed part (``mode: fixed``, a probed or registered hole): the corrected commanded
  pose in the user frame — the next start *is* that pose, as in the thesis;
- moving part (``mode: part``, a target taught relative to the tracked part): the
  correction from the target's nominal pose to the corrected one, as a user-frame
  offset (DPM semantics: position added, rotation about the TCP) attached to the
  hole, so it follows the part: next start = this correction applied to the new
  nominal pose. It is kept in the user frame rather than the hole frame because it
  is the robot's absolute error, which lives in the robot's frame: expressed in the
  hole frame, a 2.3 mm correction would turn with the part and be 0.016 mm wrong
  after a 0.4° turn of the cube, 0.2 mm after 5°.

Never trusted blindly: an entry applies only to the same robot, tool model, part
geometry, hole and mode, with the TCP and user frame it was learned in (within
``match_mm`` / ``match_deg``), and, for a fixed part, the same target. The engine
then checks the first error measured at the learned start against
``max_start_error_mm`` / ``max_start_error_deg``: over it (drift, a tool change, a
part swapped), the start is discarded with a warning in the report and the hole is
corrected from the nominal start; the entry is relearned from that correction.

Slow update (``update: ema``, the default): after a round that started from the
learned pose, the stored value moves a fraction ``alpha`` towards the new corrected
pose, so wear and temperature drift are followed while the robot's repeatability
scatter of single rounds averages out. ``replace`` keeps the latest round only,
``keep`` the first learned value.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any, Literal

import numpy as np
from pydantic import BaseModel, ConfigDict, Field, field_validator

from dpc.devices import Controller, DeviceContext, LearnedEntry, LearnedView, LearnKey, Recall
from dpc.errors import ConfigError
from dpc.recipe.schema import PluginRef
from dpc.records import Correction, PoseError
from dpc.spatial import (
    apply_correction,
    correction_between,
    invert,
    make_transform,
    matrix_to_wpr,
    mean_pose,
    pose_from_xyzwpr,
    rotation_angle_deg,
    wpr_to_matrix,
    xyzwpr_from_pose,
)
from dpc_controllers import learned_store as store


class LearnedConfig(BaseModel):
    """Config of the ``learned`` controller (mm, deg)."""

    model_config = ConfigDict(extra="forbid")

    inner: PluginRef = Field(
        default_factory=lambda: PluginRef(plugin="deadbeat"),
        description="the feedback controller that corrects from the learned start, "
        "{plugin, config} (any registered controller)",
        json_schema_extra={"plugin_kind": "controller"},
    )
    file: str | None = Field(
        None,
        description="learned-poses file (JSON), relative to the recipe's folder; reloaded by "
        "later runs. null: learn in memory for the rounds of this run only",
    )
    required: bool = Field(
        False,
        description="refuse to run when the file cannot be used (corrupt, foreign version); "
        "false: warn and run without learning from it",
    )
    max_start_error_mm: float = Field(
        0.5,
        gt=0,
        description="a learned start whose first measured error exceeds this on any of x, y, "
        "z (mm) is discarded and the hole corrected from the nominal start",
    )
    max_start_error_deg: float = Field(
        0.25, gt=0, description="the same bound on any of w, p, r (deg)"
    )
    match_mm: float = Field(
        0.5,
        gt=0,
        description="an entry applies only if the TCP, the user frame and (fixed part) the "
        "target are within this distance (mm) of those it was learned with",
    )
    match_deg: float = Field(0.2, gt=0, description="the same match on orientations (deg)")
    max_correction_mm: float = Field(
        10.0,
        gt=0,
        description="entries correcting the nominal start by more than this (mm) are not used",
    )
    max_correction_deg: float = Field(
        2.0, gt=0, description="entries correcting it by more than this angle (deg) are not used"
    )
    update: Literal["ema", "replace", "keep"] = Field(
        "ema",
        description="after a round started from the learned pose: ema moves the stored value "
        "alpha of the way to the new one (follows drift, averages repeatability); replace "
        "keeps the newest; keep the first learned",
    )
    alpha: float = Field(
        0.5, gt=0, le=1, description="weight of the newest correction in the ema update"
    )

    @field_validator("inner")
    @classmethod
    def _not_self(cls, v: PluginRef) -> PluginRef:
        if v.plugin == "learned":
            raise ValueError("the inner controller cannot be 'learned' itself")
        return v


def _distance(a: np.ndarray, b: np.ndarray) -> tuple[float, float]:
    """Position (mm) and rotation (deg) distance of two transforms."""
    d = invert(a) @ b
    return float(np.linalg.norm(a[:3, 3] - b[:3, 3])), rotation_angle_deg(d[:3, :3])


def _pose(xyzwpr: Any) -> np.ndarray:
    return pose_from_xyzwpr([float(v) for v in xyzwpr])


def _six(T: np.ndarray) -> list[float]:
    return [float(v) for v in xyzwpr_from_pose(T)]


def _correction_pose(c: Correction) -> np.ndarray:
    return make_transform(wpr_to_matrix(c.w, c.p, c.r), (c.x, c.y, c.z))


class LearnedController:
    """Wraps an inner :class:`dpc.devices.Controller` and is a :class:`dpc.devices.PoseLearner`."""

    def __init__(
        self,
        config: LearnedConfig,
        inner: Controller,
        path: Path | None,
        *,
        fresh: bool = False,
    ) -> None:
        self.config = config
        self.inner = inner
        self.path = path
        self.fresh = fresh and path is not None
        """``dpc run --fresh``: the file is neither read nor written this run."""
        self._notes: list[str] = []
        self._rejected: set[str] = set()
        self._writable = path is not None and not self.fresh
        self.entries: dict[str, dict[str, Any]] = {}
        self._problem: str | None = None
        if path is not None and not self.fresh:
            got = store.load(path)
            if got.problem:
                if config.required:
                    raise store.LearnedFileError(
                        f"learned poses required: {got.problem}",
                        hint="fix or remove the file, or set required: false to run without it",
                    )
                self._writable = False
                self._problem = got.problem
                self._notes.append(
                    f"learned poses not used: {got.problem}; this run learns in memory only "
                    "and the file is left as it is"
                )
            else:
                self.entries = got.entries

    # -- Controller -------------------------------------------------------------------

    def reset(self) -> None:
        self.inner.reset()

    def update(self, error: PoseError, dt_s: float) -> Correction:
        return self.inner.update(error, dt_s)

    # -- PoseLearner ----------------------------------------------------------------

    def notes(self) -> list[str]:
        out, self._notes = self._notes, []
        return out

    # -- LearnedPreview ---------------------------------------------------------------

    def preview(self, tool: str, part: str, holes: list[str]) -> LearnedView:
        """The entries stored for ``tool`` and ``part`` (``name@digest``) by hole, and
        what else the file holds that cannot apply to this recipe."""
        source = None if self.path is None else str(self.path)
        if self.fresh:
            return LearnedView(ignored="--fresh: learned in memory only", source=source)
        entries: dict[str, LearnedEntry] = {}
        other: list[str] = []
        part_name = part.split("@", 1)[0]
        stale, foreign = set(), set()
        for entry in self.entries.values():
            if entry["tool"] != tool or entry["part"].split("@", 1)[0] != part_name:
                foreign.add(f"{entry['part'].split('@', 1)[0]}/{entry['hole']}")
                continue
            if entry["part"] != part:
                stale.add(entry["hole"])
                continue
            if entry["hole"] not in holes:
                continue
            corr = Correction(*entry["correction"])
            entries[entry["hole"]] = LearnedEntry(
                correction_mm=corr.position_mm,
                correction_deg=corr.orientation_deg,
                updates=int(entry.get("updates", 1)),
                updated_at=entry.get("updated_at"),
            )
        if stale:
            other.append(
                f"entries for hole(s) {', '.join(sorted(stale))} were learned on another version "
                f"of part {part_name!r} (its description changed): not used"
            )
        if foreign:
            other.append(f"{len(foreign)} entr(y/ies) for other tools or parts: not used here")
        return LearnedView(entries, other, self._problem, None, source)

    def _mismatch(self, key: LearnKey, entry: dict[str, Any], nominal: np.ndarray) -> str | None:
        c = self.config
        if (key.tool2flange is None) != (entry.get("tool2flange") is None):
            return "learned with another TCP setting"
        if key.tool2flange is not None:
            mm, deg = _distance(key.tool2flange, _pose(entry["tool2flange"]))
            if mm > c.match_mm or deg > c.match_deg:
                return (
                    f"the TCP differs by {mm:.3f} mm / {deg:.3f}° from the one it was learned with"
                )
        mm, deg = _distance(key.uframe2sensor, _pose(entry["uframe2sensor"]))
        if mm > c.match_mm or deg > c.match_deg:
            return (
                f"the user frame differs by {mm:.3f} mm / {deg:.3f}° from the one it was learned in"
            )
        if key.mode == "fixed":
            mm, deg = _distance(nominal, _pose(entry["nominal2uframe"]))
            if mm > c.match_mm or deg > c.match_deg:
                return f"the target moved by {mm:.3f} mm / {deg:.3f}° since it was learned"
        corr = Correction(*entry["correction"])
        if corr.position_mm > c.max_correction_mm or corr.orientation_deg > c.max_correction_deg:
            return (
                f"its correction {corr.position_mm:.3f} mm / {corr.orientation_deg:.3f}° exceeds "
                f"max_correction_mm / max_correction_deg"
            )
        return None

    def _valid(
        self, key: LearnKey, nominal: np.ndarray, *, say: bool = True
    ) -> dict[str, Any] | None:
        """The entry for ``key`` if it applies here (``say``: note why it does not)."""
        entry = self.entries.get(key.id)
        if entry is None or key.id in self._rejected:
            return None
        why = self._mismatch(key, entry, nominal)
        if why:
            if say:
                self._notes.append(f"hole {key.hole}: learned pose not used: {why}")
            return None
        return entry

    def recall(self, key: LearnKey, nominal2uframe: np.ndarray) -> Recall | None:
        entry = self._valid(key, nominal2uframe)
        if entry is None:
            return None
        if key.mode == "fixed":
            start = _pose(entry["corrected2uframe"])
        else:
            start = apply_correction(nominal2uframe, Correction(*entry["correction"]))
        return Recall(
            start2uframe=start,
            max_error_mm=self.config.max_start_error_mm,
            max_error_deg=self.config.max_start_error_deg,
            info={"updates": int(entry.get("updates", 1)), "mode": key.mode},
        )

    def reject(self, key: LearnKey, reason: str) -> None:
        self._rejected.add(key.id)

    def learn(
        self, key: LearnKey, nominal2uframe: np.ndarray, corrected2uframe: np.ndarray
    ) -> None:
        c = self.config
        old = self._valid(key, nominal2uframe, say=False)  # recall() already said why not
        if old is not None and c.update == "keep":
            return
        correction = correction_between(nominal2uframe, corrected2uframe)
        updates = 1
        if old is not None and c.update == "ema":
            updates = int(old.get("updates", 1)) + 1
            if key.mode == "fixed":
                corrected2uframe = mean_pose(
                    [_pose(old["corrected2uframe"]), corrected2uframe], [1 - c.alpha, c.alpha]
                )
                correction = correction_between(nominal2uframe, corrected2uframe)
            else:
                blended = mean_pose(
                    [
                        _correction_pose(Correction(*old["correction"])),
                        _correction_pose(correction),
                    ],
                    [1 - c.alpha, c.alpha],
                )
                correction = Correction(*blended[:3, 3], *matrix_to_wpr(blended[:3, :3]))
                corrected2uframe = apply_correction(nominal2uframe, correction)
        now = store.now_iso()
        entry = {
            "robot": key.robot,
            "tool": key.tool,
            "part": key.part,
            "hole": key.hole,
            "mode": key.mode,
            "tool2flange": None if key.tool2flange is None else _six(key.tool2flange),
            "uframe2sensor": _six(key.uframe2sensor),
            "nominal2uframe": _six(nominal2uframe),
            "corrected2uframe": _six(corrected2uframe),
            "correction": [float(v) for v in correction],
            "updates": updates,
            "learned_at": (old or {}).get("learned_at", now),
            "updated_at": now,
        }
        self.entries[key.id] = entry
        self._rejected.discard(key.id)
        if self.path is not None and self._writable:
            try:
                store.save(self.path, {key.id: entry})
            except (store.LearnedFileError, OSError) as exc:
                self._writable = False
                msg = exc.message if isinstance(exc, ConfigError) else str(exc)
                self._notes.append(f"learned poses not saved: {msg}; learning kept in memory")


def make_learned(config: LearnedConfig, context: DeviceContext) -> LearnedController:
    """The ``learned`` factory: builds the inner controller through the job."""
    inner = context.build("controller", config.inner)
    path = None
    if config.file is not None:
        path = Path(config.file).expanduser()
        if not path.is_absolute() and context.base_dir is not None:
            path = context.base_dir / path
    return LearnedController(config, inner, path, fresh=bool(getattr(context, "fresh", False)))
