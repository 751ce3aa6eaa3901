"""Result of a control chart: panels of plotted statistics with limits and flagged points."""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any

import numpy as np

__all__ = ["SCHEMA", "ChartResult", "Panel", "ProcessParameters"]

SCHEMA = "linesight.spc/1"
"""Schema tag of :meth:`ChartResult.to_dict` output."""


def _frozen(a: np.ndarray) -> np.ndarray:
    a = np.array(a, dtype=np.float64)
    a.setflags(write=False)
    return a


def _json_number(x: float) -> float | int | None:
    if not math.isfinite(x):
        return None
    return int(x) if float(x).is_integer() and abs(x) < 2**53 else float(x)


def _json_list(a: np.ndarray, *, integral: bool = False) -> list:
    if integral:
        return [_json_number(float(v)) for v in a]
    return [None if not math.isfinite(v) else float(v) for v in a.tolist()]


@dataclass(frozen=True)
class Panel:
    """One plotted series of a chart with its centre line, limits and flagged points.

    Attributes
    ----------
    name : str
        What is plotted: ``p``, ``np``, ``c``, ``u``, ``i``, ``mr``, ``xbar``,
        ``r``, ``s``, ``ewma``, ``cusum_upper`` or ``cusum_lower``.
    statistic : (n,) float64
        The plotted statistic per point, in the unit of the chart (NaN where
        undefined, e.g. the first moving range).
    center, lcl, ucl : (n,) float64
        Centre line and control limits per point; a NaN limit means the panel
        has no limit on that side (CUSUM arms have only an upper one).
    se : (n,) float64
        Standard error of the statistic per point: the unit of the zones the
        run rules use.
    violations : dict of int to tuple of str
        0-based point index -> rules broken (see :mod:`inspection.spc.rules`).
    """

    name: str
    statistic: np.ndarray
    center: np.ndarray
    lcl: np.ndarray
    ucl: np.ndarray
    se: np.ndarray
    violations: Mapping[int, tuple[str, ...]] = field(default_factory=dict)

    def __post_init__(self) -> None:
        for attr in ("statistic", "center", "lcl", "ucl", "se"):
            object.__setattr__(self, attr, _frozen(getattr(self, attr)))
        n = self.statistic.shape
        if len(n) != 1 or any(getattr(self, a).shape != n for a in ("center", "lcl", "ucl", "se")):
            raise ValueError(
                f"panel {self.name!r}: statistic, center, lcl, ucl and se must all have shape (n,)"
            )

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready dict; point numbers in ``flagged`` are 1-based, NaN becomes ``null``."""
        return {
            "name": self.name,
            "statistic": _json_list(self.statistic),
            "center": _json_list(self.center),
            "lcl": _json_list(self.lcl),
            "ucl": _json_list(self.ucl),
            "se": _json_list(self.se),
            "flagged": [
                {"point": i + 1, "rules": list(r)} for i, r in sorted(self.violations.items())
            ],
        }


@dataclass(frozen=True)
class ProcessParameters:
    """Frozen process parameters of a chart, to apply its limits in Phase II.

    Attributes
    ----------
    chart : str
        Chart name (``p``, ``np``, ``c``, ``u``, ``imr``, ``xbar-r``, ``xbar-s``, ``ewma``, ``cusum``).
    center : float
        The process centre: fraction nonconforming for p and np, nonconformities
        per inspection unit for c, per unit for u, the process mean otherwise.
    sigma : float or None
        Process standard deviation of one observation (variables charts); None
        for attribute charts, whose sigma follows from the centre.
    design : dict
        The chart's design parameters (``nsigmas``, ``lambda``, ``k``, ``h``, ...).
    """

    chart: str
    center: float
    sigma: float | None
    design: Mapping[str, Any]

    @classmethod
    def from_dict(cls, payload: Mapping[str, Any], *, source: str = "limits") -> ProcessParameters:
        """Read the parameters back from :meth:`ChartResult.to_dict` output.

        Parameters
        ----------
        payload : mapping
            A decoded ``linesight.spc/1`` JSON document.
        source : str
            Name of where it came from (a file name), for error messages.

        Raises
        ------
        ValueError
            Naming ``source`` and the field when the document is not a
            ``linesight.spc/1`` result or its parameters are missing or invalid.
        """
        if not isinstance(payload, Mapping) or payload.get("schema") != SCHEMA:
            raise ValueError(
                f"{source}: not a {SCHEMA} document (field 'schema' must be {SCHEMA!r})"
            )
        chart = payload.get("chart")
        params = payload.get("parameters")
        if not isinstance(chart, str) or not isinstance(params, Mapping):
            raise ValueError(
                f"{source}: fields 'chart' (a string) and 'parameters' (an object) are required"
            )
        center = params.get("center")
        sigma = params.get("sigma")
        if (
            not isinstance(center, (int, float))
            or isinstance(center, bool)
            or not math.isfinite(center)
        ):
            raise ValueError(f"{source}: parameters.center must be a finite number, got {center!r}")
        if sigma is not None and (
            not isinstance(sigma, (int, float))
            or isinstance(sigma, bool)
            or not math.isfinite(sigma)
            or sigma <= 0
        ):
            raise ValueError(
                f"{source}: parameters.sigma must be a positive number or null, got {sigma!r}"
            )
        design = payload.get("design", {})
        if not isinstance(design, Mapping):
            raise ValueError(f"{source}: field 'design' must be an object")
        return cls(chart, float(center), None if sigma is None else float(sigma), dict(design))


@dataclass(frozen=True)
class ChartResult:
    """A control chart: one or two panels over the same points, and how its limits were set.

    The first panel is the chart's main statistic (p, np, c, u, individuals,
    X-bar, EWMA, CUSUM upper arm); the second, where present, its companion
    (moving range, range, standard deviation, CUSUM lower arm). The properties
    ``statistic``, ``center_line``, ``lcl``, ``ucl`` delegate to the first.

    Attributes
    ----------
    chart : str
        ``p``, ``np``, ``c``, ``u``, ``imr``, ``xbar-r``, ``xbar-s``, ``ewma`` or ``cusum``.
    panels : tuple of Panel
    sizes : (n,) float64
        Sample size per point: items inspected (p, np), inspection units (u),
        observations in the subgroup (X-bar, EWMA, CUSUM); 1 for c and I-MR.
    center : float
        Process centre (see :class:`ProcessParameters`), estimated in Phase I or given.
    sigma : float or None
        Process standard deviation of one observation; None for attribute charts.
    phase : int
        1 (parameters estimated from these points) or 2 (given, frozen).
    rules : str
        Rule set the points were tested with (``we``, ``nelson``, ``none``).
    design : dict
        Design parameters: ``nsigmas`` and chart-specific ones
        (``lambda``, ``limits``, ``k``, ``h``, ``sigma_estimator``).
    estimated : tuple of str
        Which of ``center`` and ``sigma`` were estimated from the data.
    excluded : tuple of int
        0-based points removed from the estimate by Phase I iteration.
    exclude_rules : tuple of str
        Rules whose violations removed points in Phase I.
    iterations : int
        Estimation passes made (1 when nothing was removed, 0 in Phase II).
    converged : bool
        False when Phase I stopped at its iteration limit with points still to remove.
    """

    chart: str
    panels: tuple[Panel, ...]
    sizes: np.ndarray
    center: float
    sigma: float | None
    phase: int
    rules: str
    design: Mapping[str, Any]
    estimated: tuple[str, ...] = ()
    excluded: tuple[int, ...] = ()
    exclude_rules: tuple[str, ...] = ()
    iterations: int = 0
    converged: bool = True

    def __post_init__(self) -> None:
        object.__setattr__(self, "sizes", _frozen(self.sizes))
        if not self.panels or any(p.statistic.shape != self.sizes.shape for p in self.panels):
            raise ValueError(f"chart {self.chart!r}: every panel must have one value per point")

    # -- facade over the first panel ---------------------------------------------------------
    @property
    def n_points(self) -> int:
        """Number of plotted points."""
        return int(self.sizes.size)

    @property
    def statistic(self) -> np.ndarray:
        """(n,) float64: the main panel's plotted statistic."""
        return self.panels[0].statistic

    @property
    def center_line(self) -> np.ndarray:
        """(n,) float64: the main panel's centre line."""
        return self.panels[0].center

    @property
    def lcl(self) -> np.ndarray:
        """(n,) float64: the main panel's lower control limit."""
        return self.panels[0].lcl

    @property
    def ucl(self) -> np.ndarray:
        """(n,) float64: the main panel's upper control limit."""
        return self.panels[0].ucl

    @property
    def violations(self) -> dict[int, tuple[str, ...]]:
        """0-based point -> rules broken on any panel; a companion panel's rules are prefixed ``name:``."""
        merged: dict[int, list[str]] = {}
        for k, panel in enumerate(self.panels):
            prefix = "" if k == 0 else f"{panel.name}:"
            for i, names in panel.violations.items():
                merged.setdefault(i, []).extend(prefix + n for n in names)
        return {i: tuple(v) for i, v in sorted(merged.items())}

    @property
    def parameters(self) -> ProcessParameters:
        """The frozen parameters, to apply these limits in Phase II."""
        return ProcessParameters(self.chart, self.center, self.sigma, dict(self.design))

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready dict (schema ``linesight.spc/1``): point numbers are 1-based, NaN is ``null``."""
        return {
            "schema": SCHEMA,
            "chart": self.chart,
            "phase": self.phase,
            "rules": self.rules,
            "parameters": {"center": self.center, "sigma": self.sigma},
            "estimated": list(self.estimated),
            "design": dict(self.design),
            "n_points": self.n_points,
            "sizes": _json_list(self.sizes, integral=True),
            "excluded": [i + 1 for i in self.excluded],
            "exclude_rules": list(self.exclude_rules),
            "iterations": self.iterations,
            "converged": self.converged,
            "flagged": [{"point": i + 1, "rules": list(r)} for i, r in self.violations.items()],
            "panels": [p.to_dict() for p in self.panels],
        }
