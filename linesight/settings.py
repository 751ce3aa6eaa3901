"""Inspection settings: the configuration that, with the code and the model, makes an
*inspection version*.

A settings file is TOML (or JSON) with optional tables ``[paint]`` (keys of
:class:`inspection.paint.PaintConfig`, with ``[paint.segment_overrides.<n>]`` sub-tables)
and ``[acceptance]`` (keys of :class:`inspection.decisions.AcceptanceRules`). Missing keys
take the documented defaults; unknown keys are an error that lists the valid ones.
"""

from __future__ import annotations

import hashlib
import json
import tomllib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from inspection.decisions import AcceptanceRules
from linesight import __version__

__all__ = ["InspectionSettings", "SettingsError", "load_settings", "config_hash"]


class SettingsError(ValueError):
    """A settings file that cannot be read or holds unknown keys."""


def _paint_config_cls():
    from inspection.paint import PaintConfig

    return PaintConfig


def config_hash(obj: Any) -> str:
    """Short, stable hash of a JSON-able configuration (sorted keys)."""
    blob = json.dumps(obj, sort_keys=True, separators=(",", ":"), default=str)
    return hashlib.sha256(blob.encode()).hexdigest()[:10]


@dataclass(frozen=True)
class InspectionSettings:
    paint: Any = field(default_factory=lambda: _paint_config_cls()())
    acceptance: AcceptanceRules = field(default_factory=AcceptanceRules)
    weld: dict[str, Any] = field(default_factory=dict)
    source: str | None = None  # where the settings came from, for lineage

    def to_dict(self) -> dict[str, Any]:
        return {
            "paint": self.paint.to_dict(),
            "acceptance": self.acceptance.to_dict(),
            "weld": dict(self.weld),
        }

    def paint_model_version(self) -> str:
        """Inspection version of the paint core: code version + config hash."""
        cfg = {"paint": self.paint.to_dict(), "acceptance": self.acceptance.to_dict()}
        return f"paint-{__version__}+cfg.{config_hash(cfg)}"

    def weld_model_version(self, model_tag: str) -> str:
        """Inspection version of the weld core: code version + model tag + config hash."""
        cfg = {"weld": dict(self.weld), "acceptance": self.acceptance.to_dict()}
        return f"weld-{__version__}+{model_tag}+cfg.{config_hash(cfg)}"


def load_settings(path: Path | None) -> InspectionSettings:
    """Read a TOML/JSON settings file (``None``: all defaults)."""
    if path is None:
        return InspectionSettings()
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8")
    except OSError as exc:
        raise SettingsError(f"{path}: cannot read settings ({exc.strerror or exc})") from None
    try:
        data = json.loads(text) if path.suffix.lower() == ".json" else tomllib.loads(text)
    except (json.JSONDecodeError, tomllib.TOMLDecodeError) as exc:
        raise SettingsError(
            f"{path}: not valid {path.suffix.lstrip('.') or 'TOML'}: {exc}"
        ) from None
    unknown = sorted(set(data) - {"paint", "acceptance", "weld"})
    if unknown:
        raise SettingsError(f"{path}: unknown section(s) {unknown}; valid: paint, acceptance, weld")
    try:
        paint = _paint_config_cls().from_dict(data.get("paint", {}))
        acceptance = AcceptanceRules.from_dict(data.get("acceptance", {}))
    except (TypeError, ValueError) as exc:
        raise SettingsError(f"{path}: {exc}") from None
    return InspectionSettings(
        paint=paint, acceptance=acceptance, weld=dict(data.get("weld", {})), source=str(path)
    )
