"""Tune and check the paint core's defaults on simulated parts (metrics-v1 scoring).

Simulates bumpers in memory with :func:`inspection.simulate.paint.simulate_part`, runs
:func:`inspection.paint.inspect_segment` on every segment (with the per-colour and
per-segment overrides of the configuration) and :func:`inspection.paint.merge_part_defects`
on the part, and scores every segment by the metrics-v1 rule (an observation matches a
truth when their centroids are at most 10 px + half the truth bbox diagonal apart; greedy,
one-to-one). It prints recall / precision / F per segment number and per colour with the
metrics-v1 "Average" row, recall per defect type, and what the false positives scored.

Seeds: part ``i`` uses seed ``seed0 + i``. The seeds 100-999 are reserved for tuning (the
default ``--seed0 100``); seeds >= 1000 are reserved for evaluation and refused here, so
defaults are never tuned on the evaluation data.

Usage::

    .venv/bin/python benchmarks/paint_tune.py --parts 24 --cache /tmp/paint_tune
    .venv/bin/python benchmarks/paint_tune.py --parts 24 --cache /tmp/paint_tune \\
        --set threshold_sigma=6 --sweep curved_threshold_factor=1.6,2.5,inf
    .venv/bin/python benchmarks/paint_tune.py --cache /tmp/paint_tune \\
        --variant "whitened_tier=false;washout_ratio=0"   # also score a variant
    .venv/bin/python benchmarks/paint_tune.py --config my_paint.toml   # [paint] table or flat
    .venv/bin/python benchmarks/paint_tune.py --cache /tmp/paint_tune --jobs 2 --verbose \\
        --blocks 100:24,200:16,300:12,400:24,500:12   # pool five tuning sets, 100 parts

With ``--blocks SEED0:N,...`` the sets are pooled (TP / FP / FN summed per segment; colours
cycled within each set, as ``--seed0 SEED0 --parts N`` does) and each set's Average and
white F is printed on its own line after the pooled report.

With ``--cache DIR`` simulated parts are stored as compressed ``.npz`` files and reused
(simulation is the slow part: about half a minute per part at 1024x768).

With ``--archives DIR[,DIR...]`` the parts are instead every deflectometry capture of those
archive-v1 archives (``linesight simulate paint OUT --parts N --seed S``), read through the
project's reader (:class:`inspection.io.archive.Archive`: images, phase shifts,
``pixel_to_part_mm``, colour; the truths from ``labels.json``), inspected as ``linesight
inspect`` does (colour, segment and pixel-size overrides) and scored as above, pooled over
the archives; each archive's Average and white F is printed on its own line, and so are the
re-inspected captures (``labels.json`` ``simulation.reinspection``). The archive is the
cache; nothing is written. An archive whose ``labels.json`` records a simulation seed
outside the tuning range 100-999 is refused; where no seed is recorded (an archive not made
by ``linesight simulate paint``) it cannot be checked, and the caller must pass tuning
archives only::

    .venv/bin/linesight simulate paint /tmp/paint601 --parts 24 --seed 601
    .venv/bin/python benchmarks/paint_tune.py --archives /tmp/paint601,/tmp/paint602 --verbose
"""

from __future__ import annotations

import argparse
import json
import math
import os
import statistics
import sys
import time
import tomllib
from collections import defaultdict
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from inspection.metrics.paint import greedy_match, match_radius_px, normalise_colour
from inspection.paint import PaintConfig, inspect_segment, merge_part_defects

TUNING_SEEDS = range(100, 1000)
COLOURS = ("black", "dark blue", "purple", "red", "dark silver", "white")


# --------------------------------------------------------------------------- data


@dataclass
class Part:
    seed: int
    colour: str
    shifts: tuple[float, ...]
    axis: str
    schedule: str
    segments: dict[int, list[np.ndarray]]
    affines: dict[int, np.ndarray]
    truth: dict[int, list[tuple[str, str, tuple[float, float], tuple[int, int, int, int]]]]
    # segment -> [(defect_id, type, centroid_px, bbox_px)]
    name: str = ""  # how reports name the part: the seed, or "<archive seed>:<capture id>"
    reinspection: bool = False  # an archive capture of a part captured before

    def __post_init__(self) -> None:
        self.name = self.name or str(self.seed)


def simulate(seed: int, colour: str, size: tuple[int, int]) -> Part:
    from inspection.simulate.paint import simulate_part

    sp = simulate_part(
        np.random.default_rng(seed), part_id=f"TUNE-{seed}", colour=colour, size=size
    )
    truth: dict[int, list] = defaultdict(list)
    for d in sp.defects:
        for s in d.seen_in:
            truth[s.segment].append((d.defect_id, d.type, tuple(s.centroid_px), tuple(s.bbox_px)))
    return Part(
        seed=seed,
        colour=sp.colour,
        shifts=tuple(sp.shifts_rad),
        axis=sp.axis,
        schedule=sp.schedule,
        segments={s.number: s.images for s in sp.segments},
        affines={s.number: np.asarray(s.pixel_to_part_mm) for s in sp.segments},
        truth=dict(truth),
    )


def save_part(part: Part, path: Path) -> None:
    arrays = {f"seg{n}": np.stack(imgs) for n, imgs in part.segments.items()}
    arrays.update({f"aff{n}": a for n, a in part.affines.items()})
    meta = {
        "seed": part.seed,
        "colour": part.colour,
        "shifts": list(part.shifts),
        "axis": part.axis,
        "schedule": part.schedule,
        "truth": {
            str(k): [[a, b, list(c), list(d)] for a, b, c, d in v] for k, v in part.truth.items()
        },
    }
    tmp = path.with_suffix(".tmp.npz")
    np.savez_compressed(tmp, meta=np.array(json.dumps(meta)), **arrays)
    os.replace(tmp, path)


def load_part(path: Path) -> Part:
    with np.load(path) as z:
        meta = json.loads(str(z["meta"]))
        segs = {int(k[3:]): list(z[k]) for k in z.files if k.startswith("seg")}
        affs = {int(k[3:]): z[k] for k in z.files if k.startswith("aff")}
    truth = {
        int(k): [(a, b, tuple(c), tuple(d)) for a, b, c, d in v] for k, v in meta["truth"].items()
    }
    return Part(
        meta["seed"],
        meta["colour"],
        tuple(meta["shifts"]),
        meta["axis"],
        meta["schedule"],
        segs,
        affs,
        truth,
    )


def get_part(seed: int, colour: str, size: tuple[int, int], cache: Path | None) -> Part:
    if cache is not None:
        path = cache / f"part{seed}_{colour.replace(' ', '-')}_{size[0]}x{size[1]}.npz"
        if path.exists():
            return load_part(path)
        part = simulate(seed, colour, size)
        cache.mkdir(parents=True, exist_ok=True)
        save_part(part, path)
        return part
    return simulate(seed, colour, size)


# --------------------------------------------------------------------------- scoring


@dataclass
class Counts:
    tp: int = 0
    fp: int = 0
    fn: int = 0

    def add(self, other: Counts) -> None:
        self.tp += other.tp
        self.fp += other.fp
        self.fn += other.fn

    @property
    def recall(self) -> float:
        return self.tp / (self.tp + self.fn) if self.tp + self.fn else math.nan

    @property
    def precision(self) -> float:
        return self.tp / (self.tp + self.fp) if self.tp + self.fp else math.nan


def f_measure(p: float, r: float) -> float:
    if math.isnan(p) or math.isnan(r) or p + r == 0:
        return math.nan
    return 2 * p * r / (p + r)


@dataclass
class PartScore:
    seed: int
    colour: str
    schedule: str
    per_segment: dict[int, Counts] = field(default_factory=dict)
    found_types: list[tuple[str, bool]] = field(default_factory=list)
    fp_scores: list[tuple[int, float, int, tuple[int, int]]] = field(default_factory=list)
    # (segment, score, area, centroid)
    tp_scores: list[tuple[float, int]] = field(default_factory=list)  # (score, area)
    misses: list[str] = field(default_factory=list)
    n_part_defects: int = 0
    seconds: float = 0.0
    name: str = ""
    reinspection: bool = False


def score_part(part: Part, cfg: PaintConfig) -> PartScore:
    out = PartScore(
        part.seed, part.colour, part.schedule, name=part.name, reinspection=part.reinspection
    )
    base = cfg.for_colour(part.colour)
    detections = {}
    t0 = time.perf_counter()
    for n, imgs in sorted(part.segments.items()):
        # as linesight inspect: colour, then segment, then pixel-size (auto binning)
        mm_per_px = float(np.sqrt(abs(np.linalg.det(np.asarray(part.affines[n])[:, :2]))))
        seg_cfg = base.for_segment(n).for_pixel_size(mm_per_px, imgs[0].shape[::-1])
        res = inspect_segment(imgs, part.shifts, part.axis, seg_cfg)
        detections[n] = res.defects
        truths = part.truth.get(n, [])
        t_xy = np.array([t[2] for t in truths], float).reshape(-1, 2)
        radius = (
            match_radius_px(np.array([t[3] for t in truths], float).reshape(-1, 4))
            if truths
            else np.zeros(0)
        )
        p_xy = np.array([d.centroid_px for d in res.defects], float).reshape(-1, 2)
        pairs = greedy_match(t_xy, radius, p_xy)
        matched_t = {i for i, _, _ in pairs}
        matched_p = {j for _, j, _ in pairs}
        out.per_segment[n] = Counts(
            len(matched_t), len(res.defects) - len(matched_p), len(truths) - len(matched_t)
        )
        out.found_types += [(t[1], i in matched_t) for i, t in enumerate(truths)]
        out.fp_scores += [
            (n, d.score, d.area_px, tuple(int(v) for v in d.centroid_px))
            for j, d in enumerate(res.defects)
            if j not in matched_p
        ]
        out.tp_scores += [(res.defects[j].score, res.defects[j].area_px) for _, j, _ in pairs]
        for i, t in enumerate(truths):
            if i in matched_t:
                continue
            near = [
                (np.hypot(d.centroid_px[0] - t[2][0], d.centroid_px[1] - t[2][1]), why, d)
                for d, why in res.rejected
            ]
            near += [
                (np.hypot(d.centroid_px[0] - t[2][0], d.centroid_px[1] - t[2][1]), "kept", d)
                for d in res.defects
            ]
            note = "nothing near"
            if near:
                dist, why, d = min(near, key=lambda z: z[0])
                if dist < 60:
                    note = f"nearest {why} at {dist:.0f} px (score {d.score:.1f}, area {d.area_px})"
            out.misses.append(
                f"seed {part.name} seg {n} {t[1]} at ({t[2][0]:.0f}, {t[2][1]:.0f}) "
                f"bbox {t[3]}: {note}"
            )
    out.n_part_defects = len(merge_part_defects(detections, part.affines, cfg))
    out.seconds = time.perf_counter() - t0
    return out


def _work(args) -> list[PartScore]:
    seed, colour, size, cache, configs = args
    part = get_part(seed, colour, size, cache)
    return [score_part(part, c) for c in configs]


def _work_archive(args) -> list[PartScore]:
    root, ref, seed, configs = args
    part = load_archive_part(root, ref, seed)
    return [score_part(part, c) for c in configs]


# --------------------------------------------------------------------------- archives


def _simulation_record(root: Path, ref) -> dict:
    """``labels.json``'s ``simulation`` object (written by ``linesight simulate paint``).

    The archive reader's :class:`~inspection.io.models.PaintLabels` ignores this field
    (archive-v1 lets writers add fields), so it is read here from the same file, only to
    learn the simulation seed and whether the capture is a re-inspection.
    """
    path = root / "labels" / ref.day / ref.station_id / ref.capture_id / "labels.json"
    try:
        sim = json.loads(path.read_text(encoding="utf-8")).get("simulation")
    except (OSError, ValueError, AttributeError):
        return {}
    return sim if isinstance(sim, dict) else {}


def archive_jobs(roots: list[Path]) -> list[tuple[Path, object, int | None, bool]]:
    """Every labelled deflectometry capture of the archives: ``(root, ref, seed, reinspection)``.

    Exits when an archive records a simulation seed outside the tuning range (seeds >= 1000
    belong to evaluation); warns when it records none (then it cannot be checked).
    """
    from inspection.io.archive import Archive

    out = []
    for root in roots:
        archive = Archive(root)
        n_before = len(out)
        unchecked = 0
        for ref in archive.capture_refs():
            station = archive.stations.get(ref.station_id)
            if station is None or station.kind != "deflectometry":
                continue
            sim = _simulation_record(archive.root, ref)
            seed = sim.get("seed")
            if isinstance(seed, int) and seed not in TUNING_SEEDS:  # before any truth is read
                sys.exit(
                    f"{root}: {ref.capture_id} was simulated with seed {seed}, outside the "
                    "tuning range 100-999 (seeds >= 1000 are reserved for evaluation)"
                )
            if archive.labels(ref) is None:
                continue
            if not isinstance(seed, int):
                unchecked += 1
                seed = None
            out.append((archive.root, ref, seed, bool(sim.get("reinspection", False))))
        if len(out) == n_before:
            sys.exit(f"{root}: no labelled deflectometry capture")
        if unchecked:
            print(
                f"warning: {root}: {unchecked} captures record no simulation seed; pass only "
                "archives of tuning seeds (100-999)",
                file=sys.stderr,
            )
    return out


def load_archive_part(root: Path, ref, seed: int | None) -> Part:
    """One archive capture as a :class:`Part`, read with :class:`inspection.io.archive.Archive`."""
    from inspection.io.archive import Archive

    archive = Archive(root)
    capture = archive.open_capture(ref)
    labels = archive.labels(ref)
    meta = capture.meta
    truth: dict[int, list] = defaultdict(list)
    for d in labels.defects:
        for s in d.seen_in:
            truth[s.segment].append(
                (d.defect_id, d.type or "", tuple(s.centroid_px), tuple(s.bbox_px))
            )
    sim = _simulation_record(archive.root, ref)
    return Part(
        seed=seed if seed is not None else -1,
        colour=normalise_colour(meta.part.colour),
        shifts=tuple(meta.pattern.phase_shifts_rad),
        axis=meta.pattern.axis,
        schedule=str(sim.get("schedule", "")),
        segments={seg.segment: capture.segment_images(seg.segment) for seg in meta.segments},
        affines={
            seg.segment: np.asarray(seg.pixel_to_part_mm, dtype=np.float64) for seg in meta.segments
        },
        truth=dict(truth),
        name=f"{seed if seed is not None else root.name}:{ref.capture_id}",
        reinspection=bool(sim.get("reinspection", False)),
    )


# --------------------------------------------------------------------------- report


def table(rows: dict, title: str) -> tuple[float, float, float, float]:
    print(f"\n{title:<14s} {'TP':>4s} {'FP':>4s} {'FN':>4s} {'recall':>7s} {'prec':>7s} {'F':>7s}")
    rs, ps, fs = [], [], []
    for key in sorted(rows, key=lambda k: (isinstance(k, str), k)):
        c = rows[key]
        r, p = c.recall, c.precision
        f = f_measure(p, r)
        print(
            f"{key!s:<14s} {c.tp:4d} {c.fp:4d} {c.fn:4d} {_fmt(r):>7s} {_fmt(p):>7s} {_fmt(f):>7s}"
        )
        if not math.isnan(r):
            rs.append(r)
        if not math.isnan(p):
            ps.append(p)
        if not math.isnan(f):
            fs.append(f)
    mr = statistics.mean(rs) if rs else math.nan
    mp = statistics.mean(ps) if ps else math.nan
    mf = f_measure(mp, mr)
    mean_f = statistics.mean(fs) if fs else math.nan
    print(
        f"{'Average':<14s} {'':4s} {'':4s} {'':4s} {_fmt(mr):>7s} {_fmt(mp):>7s} {_fmt(mf):>7s}"
        f"   (mean of row F: {_fmt(mean_f)})"
    )
    return mr, mp, mf, mean_f


def _fmt(x: float) -> str:
    return "NA" if math.isnan(x) else f"{x:.2f}"


def report(scores: list[PartScore], label: str, verbose: bool) -> tuple[float, ...]:
    seg_rows: dict[int, Counts] = defaultdict(Counts)
    col_rows: dict[str, Counts] = defaultdict(Counts)
    for s in scores:
        for n, c in s.per_segment.items():
            seg_rows[n].add(c)
            col_rows[s.colour].add(c)
    print(
        f"\n===== {label}  ({len(scores)} parts, {sum(x.seconds for x in scores):.1f} s inspecting)"
    )
    if verbose:
        seg = table(seg_rows, "segment")
    else:
        table({"all": _total(seg_rows)}, "pooled")
        seg = _average_only(seg_rows)
    table(col_rows, "colour")
    types: dict[str, list[bool]] = defaultdict(list)
    for s in scores:
        for t, ok in s.found_types:
            types[t].append(ok)
    print(
        "\nrecall by type: " + ", ".join(f"{t} {sum(v)}/{len(v)}" for t, v in sorted(types.items()))
    )
    fps = sorted(
        (sc, a, f"{s.name}/{n}@{xy[0]},{xy[1]}") for s in scores for n, sc, a, xy in s.fp_scores
    )
    tps = sorted(x for s in scores for x in s.tp_scores)
    if fps:
        shown = fps if verbose else fps[-12:]
        print(
            f"FP (score, area, seed/segment@x,y), {'all' if verbose else 'highest 12'}: "
            + ", ".join(f"({sc:.1f}, {a}, {n})" for sc, a, n in shown)
        )
    if tps:
        sc = np.array([t[0] for t in tps])
        ar = np.array([t[1] for t in tps])
        print(
            f"TP scores: min {sc.min():.1f}, 10% {np.percentile(sc, 10):.1f}, median {np.median(sc):.1f}; "
            f"TP areas: 10% {np.percentile(ar, 10):.0f}, median {np.median(ar):.0f}, "
            f"90% {np.percentile(ar, 90):.0f}, max {ar.max()}"
        )
    misses = [m for s in scores for m in s.misses]
    if misses and verbose:
        print("missed:\n  " + "\n  ".join(misses))
    white = col_rows.get("white")
    wf = f_measure(white.precision, white.recall) if white else math.nan
    print(
        f"SUMMARY {label}: per-segment Average F {_fmt(seg[2])} (R {_fmt(seg[0])}, P {_fmt(seg[1])}); "
        f"white F {_fmt(wf)} (F {seg[2]:.3f}, white {wf:.3f})"
    )
    return seg


def block_summary(scores: list[PartScore]) -> tuple[float, float, float, float]:
    """Per-segment Average R, P, F and white F of one set of parts, without the tables."""
    seg_rows: dict[int, Counts] = defaultdict(Counts)
    white = Counts()
    for s in scores:
        for n, c in s.per_segment.items():
            seg_rows[n].add(c)
            if s.colour == "white":
                white.add(c)
    mr, mp, mf, _ = _average_only(seg_rows)
    return mr, mp, mf, f_measure(white.precision, white.recall)


def parse_blocks(text: str) -> list[tuple[int, int]]:
    """``"100:24,200:16"`` -> ``[(100, 24), (200, 16)]`` (first seed, number of parts)."""
    out = []
    for item in text.split(","):
        try:
            seed0, n = (int(v) for v in item.split(":"))
        except ValueError:
            sys.exit(f"--blocks: {item!r} is not SEED0:PARTS (e.g. 100:24)")
        out.append((seed0, n))
    return out


def _total(rows: dict[int, Counts]) -> Counts:
    c = Counts()
    for v in rows.values():
        c.add(v)
    return c


def _average_only(rows: dict[int, Counts]) -> tuple[float, float, float, float]:
    rs = [c.recall for c in rows.values() if not math.isnan(c.recall)]
    ps = [c.precision for c in rows.values() if not math.isnan(c.precision)]
    fs = [f_measure(c.precision, c.recall) for c in rows.values()]
    fs = [f for f in fs if not math.isnan(f)]
    mr = statistics.mean(rs) if rs else math.nan
    mp = statistics.mean(ps) if ps else math.nan
    return mr, mp, f_measure(mp, mr), (statistics.mean(fs) if fs else math.nan)


# --------------------------------------------------------------------------- main


def _value(text: str):
    try:
        return json.loads(text)
    except json.JSONDecodeError:
        if text.lower() in ("inf", "infinity"):
            return math.inf
        return text


def load_config(path: str | None, sets: list[str]) -> PaintConfig:
    d: dict = {}
    if path:
        p = Path(path)
        data = tomllib.loads(p.read_text()) if p.suffix == ".toml" else json.loads(p.read_text())
        d = data.get("paint", data)
    for item in sets:
        k, v = item.split("=", 1)
        d[k.strip()] = _value(v)
    return PaintConfig.from_dict(d)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--parts", type=int, default=24)
    ap.add_argument("--seed0", type=int, default=100, help="first tuning seed (100-999)")
    ap.add_argument("--size", default="1024x768")
    ap.add_argument("--cache", type=Path, default=None, help="folder for simulated parts (.npz)")
    ap.add_argument("--config", default=None, help="TOML/JSON paint config ([paint] table or flat)")
    ap.add_argument("--set", action="append", default=[], help="override a field: key=value (JSON)")
    ap.add_argument("--sweep", default=None, help="key=v1,v2,...: one run per value")
    ap.add_argument(
        "--variant",
        action="append",
        default=[],
        help="also score a variant: 'key=value;key=value' (JSON values) on top of the config",
    )
    ap.add_argument(
        "--blocks",
        default=None,
        help="pool several sets: SEED0:PARTS,SEED0:PARTS,... (replaces --seed0/--parts)",
    )
    ap.add_argument(
        "--archives",
        default=None,
        help="score every paint capture of these archive-v1 archives (DIR,DIR,...; tuning "
        "seeds only) instead of simulating parts (replaces --seed0/--parts/--blocks)",
    )
    ap.add_argument("--jobs", type=int, default=1)
    ap.add_argument("--colours", default=",".join(COLOURS), help="comma list, cycled over parts")
    ap.add_argument("--verbose", action="store_true", help="print the per-segment table")
    args = ap.parse_args()
    blocks = parse_blocks(args.blocks) if args.blocks else [(args.seed0, args.parts)]
    for seed0, n in blocks:
        if seed0 < TUNING_SEEDS.start or seed0 + n > TUNING_SEEDS.stop:
            sys.exit(
                f"seeds {seed0}..{seed0 + n - 1} leave the tuning range 100-999 "
                "(seeds >= 1000 are reserved for evaluation)"
            )
    size = tuple(int(v) for v in args.size.lower().split("x"))
    base = load_config(args.config, args.set)
    configs = [("config", base)]
    if args.sweep:
        key, vals = args.sweep.split("=", 1)
        configs = []
        for v in vals.split(","):
            d = base.to_dict()
            d[key] = _value(v)
            configs.append((f"{key}={v}", PaintConfig.from_dict(d)))
    for text in args.variant:
        d = base.to_dict()
        for item in text.split(";"):
            k, v = item.split("=", 1)
            d[k.strip()] = _value(v)
        configs.append((text, PaintConfig.from_dict(d)))
    cfgs = [c for _, c in configs]
    if args.archives:
        captures = archive_jobs([Path(v) for v in args.archives.split(",") if v])
        jobs = [(root, ref, seed, cfgs) for root, ref, seed, _ in captures]
        work = _work_archive
        groups: list[tuple[str, list[int]]] = []
        for root in dict.fromkeys(root for root, _, _, _ in captures):
            idx = [i for i, c in enumerate(captures) if c[0] == root]
            seeds = sorted({captures[i][2] for i in idx if captures[i][2] is not None})
            tag = f"seed {','.join(map(str, seeds))}" if seeds else "seed not recorded"
            groups.append((f"archive {root.name} ({tag}, {len(idx)} captures)", idx))
        again = [i for i, c in enumerate(captures) if c[3]]
        if again:
            groups.append((f"re-inspections ({len(again)} captures)", again))
    else:
        colours = [c.strip() for c in args.colours.split(",")]
        jobs = [
            (seed0 + i, colours[i % len(colours)], size, args.cache, cfgs)
            for seed0, n in blocks
            for i in range(n)
        ]
        work = _work
        groups = []
        if len(blocks) > 1:
            start = 0
            for seed0, n in blocks:
                groups.append(
                    (f"set {seed0}-{seed0 + n - 1} ({n} parts)", list(range(start, start + n)))
                )
                start += n
    if args.jobs > 1:
        with ProcessPoolExecutor(args.jobs) as ex:
            results = list(ex.map(work, jobs))
    else:
        results = [work(j) for j in jobs]
    summary = []
    for k, (label, _) in enumerate(configs):
        summary.append((label, report([r[k] for r in results], label, args.verbose)))
        for name, idx in groups:
            part_scores = [results[i][k] for i in idx]
            r, p, f, wf = block_summary(part_scores)
            c = Counts()
            for ps in part_scores:
                for v in ps.per_segment.values():
                    c.add(v)
            print(
                f"  {name}: Average F {_fmt(f)} (R {_fmt(r)}, P {_fmt(p)}); white F {_fmt(wf)}; "
                f"TP {c.tp} FP {c.fp} FN {c.fn} (F {f:.3f}, white {wf:.3f})"
            )
    if len(configs) > 1:
        print(
            "\nsweep: "
            + "; ".join(
                f"{lab}: F {_fmt(s[2])} (R {_fmt(s[0])} P {_fmt(s[1])})" for lab, s in summary
            )
        )


if __name__ == "__main__":
    main()
