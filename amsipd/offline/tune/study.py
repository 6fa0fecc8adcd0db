"""The study: Optuna's ask and tell in this process, the runs on an engine, the results on disk.

:func:`tune` checks everything a user can get wrong before it writes anything (the scenes, the
storage, the output folder, the cluster), then opens or resumes the study in its journal file,
computes the references it lacks (once: :mod:`.cache`), and runs trials until the study holds
``trials`` complete ones. After every trial it rewrites ``DIR/trials.csv`` and the best scene
files; at the end also the figures and ``DIR/summary.json``. Every file is written whole to a
temporary name and then renamed, so a study stopped at any moment leaves no half-written file.

A study killed mid-way (``kill -9``, a reboot) leaves its last trial RUNNING in the journal: the
next ``amsipd tune`` on the storage marks it failed and runs its parameters again first (a trial
is deterministic, so nothing is lost). One ``amsipd tune`` at a time per storage: the workers are
what scales (``--workers``, ``--cluster``).
"""

from __future__ import annotations

import csv
import io
import json
import math
import os
import time
import warnings
from dataclasses import dataclass, field
from pathlib import Path

import yaml

from ...core.scan import REFERENCE_GRID
from ...core.world import World, load_world
from ...errors import ConfigError
from ...schema.loading import read_yaml
from ...schema.robot_scene import GAConfig
from ..simulate import Progress, reference_S_max
from . import cache as refcache
from .engine import open_engine
from .trial import SPACE, Case, _world, ga_config, run_case, score, suggest

STUDY_NAME = "amsipd-tune"
DIRECTIONS = ("maximize", "minimize")  # quality, population (trial.py)
REFERENCE_CHUNK = 4  # reference frames per job (the jobs spread over the workers)


@dataclass
class TuneOptions:
    """``amsipd tune``'s arguments (docs/tune.md)."""

    scenes: list[str]
    storage: Path
    out: Path
    trials: int
    seeds: int = 5
    frames: int | None = None  # the first F frames of each path (None: the whole path)
    workers: int = 1
    cluster: str | None = None
    cluster_timeout_s: float = 10.0
    scan_every: int = 33
    floors: dict[str, float] = field(default_factory=dict)  # scene name -> S floor of the actual arm
    budget: int | None = None  # the largest population (default: the schema's default population)
    study_name: str = STUDY_NAME
    cache: Path | None = None
    sampler_seed: int = 0
    progress: bool = False
    command: str = ""


# --------------------------------------------------------------------------- checks before anything


def _probe_dir(d: Path) -> None:
    probe = d / f".amsipd-write-test-{os.getpid()}"
    probe.write_bytes(b"")
    probe.unlink()


def check_storage(path: Path) -> None:
    """The journal file can be appended to (an existing one) or created (a new one); nothing is
    left behind by the check."""
    path = Path(path)
    try:
        if path.exists():
            if not path.is_file():
                raise ConfigError([f"--storage {path}: <argument>: not a file (allowed: an Optuna "
                                   "journal file, new or from an earlier amsipd tune)"])
            with open(path, "ab"):
                pass
        else:
            _probe_dir(path.parent if str(path.parent) else Path("."))
    except OSError as e:
        raise ConfigError([f"--storage {path}: <argument>: cannot write it: {e.strerror} "
                           "(allowed: a file in a directory you can write)"]) from None


def check_out(out: Path) -> None:
    """The output folder exists and is writable, or can be created (it is created only when the
    study starts)."""
    out = Path(out)
    d = out
    while not d.exists() and d != d.parent:
        d = d.parent
    try:
        if not d.is_dir():
            raise NotADirectoryError(20, "not a directory")
        _probe_dir(d)
    except OSError as e:
        raise ConfigError([f"--out {out}: <argument>: cannot write there: {e.strerror} "
                           "(allowed: a directory you can write)"]) from None


def _worlds(scenes: list[str]) -> list[World]:
    worlds, problems = [], []
    for name in scenes:
        try:
            worlds.append(load_world(name))
        except ConfigError as e:
            problems += e.problems
    if problems:
        raise ConfigError(problems)
    names = [w.scene.name for w in worlds]
    if len(set(names)) != len(names):
        raise ConfigError([f"--scene: <argument>: a scene named twice ({', '.join(names)}) "
                           "(allowed: each scene once)"])
    return worlds


# --------------------------------------------------------------------------- references


def reference_job(loaded, key: str, frames: list[int], grid: int, seed: int) -> dict[int, float]:
    """S_max of ``frames`` (a job on a worker)."""
    world = _world(key, loaded)
    return {f: reference_S_max(world, f, grid, seed) for f in frames}


def _frames(world: World, frames: int | None) -> int:
    whole = int(math.floor(world.scene.path.duration_s * refcache.FRAME_RATE_HZ)) + 1
    return whole if frames is None else max(1, min(frames, whole))


def references(worlds: list[World], seeds: list[int], frames: int | None, scan_every: int,
               store: refcache.ReferenceCache, engine, progress: bool) -> dict:
    """S_max per (scene, seed) and frame: from the cache, the missing ones computed on the
    engine and added to it. Returns {(scene name, seed): {frame: S_max}}."""
    out, need, jobs = {}, {}, []
    for w in worlds:
        grid = REFERENCE_GRID[w.arm.kind]
        wkey = refcache.reference_key(refcache.reference_doc(w, grid, 0))
        wanted = list(range(0, _frames(w, frames), scan_every))
        for seed in seeds:
            doc = refcache.reference_doc(w, grid, seed)
            key = refcache.reference_key(doc)
            if key not in need:
                have = store.load(key)
                missing = [f for f in wanted if f not in have]
                need[key] = (doc, have, missing)
                for k in range(0, len(missing), REFERENCE_CHUNK):
                    jobs.append((key, (reference_job, (w.config, wkey, missing[k:k + REFERENCE_CHUNK],
                                                       grid, seed))))
            out[(w.scene.name, seed)] = key
    if jobs:
        bar = Progress(len(jobs), "tune: references", progress)
        count = [0]

        def tick():
            count[0] += 1
            bar.update(count[0], f"{count[0]}/{len(jobs)} jobs")

        results = engine.map([j for _, j in jobs], tick)
        bar.done()
        new: dict[str, dict] = {}
        for (key, _), res in zip(jobs, results):
            new.setdefault(key, {}).update(res)
        for key, vals in new.items():
            doc, have, _ = need[key]
            store.store(key, doc, vals)
            have.update(vals)
    wanted = {w.scene.name: range(0, _frames(w, frames), scan_every) for w in worlds}
    return {(name, seed): {f: need[key][1][f] for f in wanted[name]}
            for (name, seed), key in out.items()}


# --------------------------------------------------------------------------- the study


def _optuna():
    try:
        import optuna
    except ImportError:
        raise ConfigError(["amsipd tune: <command>: Optuna is not installed (allowed: pip install "
                           "'amsipd[tune]')"]) from None
    optuna.logging.set_verbosity(optuna.logging.WARNING)
    warnings.filterwarnings("ignore", category=optuna.exceptions.ExperimentalWarning)
    return optuna


def measure_of(opts: TuneOptions, worlds: list[World], budget: int) -> dict:
    """What the study's trials are measured on (a resumed study must be measured the same)."""
    import hashlib

    def sha(w: World) -> str:
        doc = {"scene": w.config.scene.model_dump(mode="json", exclude={"name", "optimizer", "control"}),
               "robot": w.config.robot.model_dump(mode="json")}
        return hashlib.sha256(json.dumps(doc, sort_keys=True).encode()).hexdigest()[:16]

    return {"scenes": [w.scene.name for w in worlds], "scene_sha": [sha(w) for w in worlds],
            "seeds": opts.seeds, "frames": opts.frames, "scan_every": opts.scan_every,
            "floors": {w.scene.name: float(opts.floors.get(w.scene.name, 0.0)) for w in worlds},
            "budget": budget}


def open_study(opts: TuneOptions, worlds: list[World], measure: dict):
    """The study in the journal file (new, or resumed: its interrupted trials failed and queued
    again), with a sampler seeded by the trials it already holds (a resumed study does not draw
    its first random trials again)."""
    optuna = _optuna()
    from optuna.storages import JournalStorage
    from optuna.storages.journal import JournalFileBackend
    from optuna.trial import TrialState

    try:
        storage = JournalStorage(JournalFileBackend(str(opts.storage)))
        names = [s.study_name for s in storage.get_all_studies()]
    except Exception as e:  # a file that is not a journal
        raise ConfigError([f"--storage {opts.storage}: <argument>: not an Optuna journal "
                           f"({type(e).__name__}: {str(e).splitlines()[0] if str(e) else ''}) "
                           "(allowed: a new file or one written by amsipd tune)"]) from None
    held = 0
    if opts.study_name in names:
        held = len(optuna.load_study(study_name=opts.study_name, storage=storage).trials)
    # the constraints are the trials' own (Trial.set_constraint, Optuna 5): the sampler reads them
    sampler = optuna.samplers.TPESampler(seed=opts.sampler_seed + held, multivariate=True,
                                         n_startup_trials=min(10, max(2, opts.trials // 4)))
    study = optuna.create_study(storage=storage, study_name=opts.study_name, sampler=sampler,
                                directions=list(DIRECTIONS), load_if_exists=True)
    if [d.name.lower() for d in study.directions] != list(DIRECTIONS):
        raise ConfigError([f"--storage {opts.storage}: <argument>: study {opts.study_name} is not "
                           "an amsipd tune study (allowed: another --study-name or storage)"])
    old = study.user_attrs.get("measure")
    if old is None:
        study.set_user_attr("measure", measure)
    elif old != measure:
        diff = ", ".join(f"{k} {old.get(k)!r} there, {measure[k]!r} now" for k in measure
                         if old.get(k) != measure[k])
        raise ConfigError([f"--storage {opts.storage}: <argument>: study {opts.study_name} was "
                           f"measured otherwise ({diff}) (allowed: the same scenes, seeds, "
                           "--frames, --scan-every, floors and budget, or another --storage)"])
    for t in study.get_trials(deepcopy=False, states=(TrialState.RUNNING,)):
        study._storage.set_trial_state_values(t._trial_id, TrialState.FAIL)
        _again(study, t)
    if held == 0:  # the first trial is today's block: the study measures it the same way
        base = _base(worlds[0])
        study.enqueue_trial({k: getattr(base, k) for k in SPACE}, user_attrs={"baseline": True})
    return study


def _again(study, trial) -> None:
    """Queue an interrupted trial's parameters to run first (its baseline mark kept)."""
    keep = {k: v for k, v in trial.user_attrs.items() if k == "baseline"}
    study.enqueue_trial(dict(trial.params), user_attrs={**keep, "retry_of": trial.number})


def _base(world: World) -> GAConfig:
    return world.config.scene.optimizer


def complete_trials(study) -> list:
    from optuna.trial import TrialState

    return sorted(study.get_trials(deepcopy=False, states=(TrialState.COMPLETE,)),
                  key=lambda t: t.number)


def best_trial(trials: list):
    """Of the complete trials: the feasible one of the best quality (then the smaller
    population, then the earlier); where none is feasible, the least violation."""
    if not trials:
        return None
    feasible = [t for t in trials if t.user_attrs.get("feasible")]
    if feasible:
        return max(feasible, key=lambda t: (t.values[0], -t.values[1], -t.number))
    return max(trials, key=lambda t: (-sum(max(0.0, c) for c in t.user_attrs["constraints"]),
                                      t.values[0], -t.number))


def tune(opts: TuneOptions) -> dict:
    """Run (or resume) the study to ``opts.trials`` complete trials; returns the summary."""
    _optuna()
    worlds = _worlds(opts.scenes)
    unknown = sorted(set(opts.floors) - {w.scene.name for w in worlds})
    if unknown:
        raise ConfigError([f"--s-floor {', '.join(unknown)}: <argument>: not a scene of the "
                           f"study (allowed: {', '.join(w.scene.name for w in worlds)})"])
    check_storage(opts.storage)
    check_out(opts.out)
    budget = opts.budget or _base(worlds[0]).population
    engine = open_engine(opts.workers, opts.cluster, opts.cluster_timeout_s)
    t_start = time.perf_counter()
    try:
        study = open_study(opts, worlds, measure_of(opts, worlds, budget))
        opts.out.mkdir(parents=True, exist_ok=True)
        seeds = list(range(1, opts.seeds + 1))
        store = refcache.ReferenceCache(opts.cache or refcache.default_root())
        refs = references(worlds, seeds, opts.frames, opts.scan_every, store, engine, opts.progress)
        cases = []
        for w in worlds:
            wkey = refcache.reference_key(refcache.reference_doc(w, REFERENCE_GRID[w.arm.kind], 0))
            cases += [Case(w.config, wkey, s, opts.frames, opts.scan_every) for s in seeds]
        done = len(complete_trials(study))
        todo = max(0, opts.trials - done)
        bar = Progress(todo * len(cases), "tune", opts.progress)
        runs = [0]
        best = best_trial(complete_trials(study))
        try:
            for k in range(todo):
                best = _one_trial(study, opts, worlds, cases, refs, engine, budget, bar, runs,
                                  done + k, best)
                write_tables(study, opts, worlds)
        finally:
            bar.done()
        summary = write_all(study, opts, worlds, time.perf_counter() - t_start, engine.where)
    finally:
        engine.close()
    return summary


def _one_trial(study, opts, worlds, cases, refs, engine, budget, bar, runs, number, best):
    from optuna.trial import TrialState

    trial = study.ask()
    params = suggest(trial)
    configs = {w.scene.name: ga_config(params, _base(w)) for w in worlds}
    first = configs[worlds[0].scene.name]
    trial.set_user_attr("config", {k: getattr(first, k) for k in SPACE})
    t0 = time.perf_counter()
    label = "-" if best is None else f"{best.values[0]:.4f}"

    def tick():
        runs[0] += 1
        el = time.perf_counter() - bar.t0
        eta = el / runs[0] * (bar.total - runs[0])
        bar.update(runs[0], f"trial {number + 1}/{opts.trials} best {label} ETA {_clock(eta)}")

    jobs = [(run_case, (c, configs[c.scene].model_dump(), refs[(c.scene, c.seed)])) for c in cases]
    try:
        results = engine.map(jobs, tick)
    except BaseException as e:
        study.tell(trial, state=TrialState.FAIL)
        if isinstance(e, KeyboardInterrupt):  # stopped, not wrong: it runs first next time
            _again(study, study.trials[trial.number])
        raise
    s = score(results, [w.scene.name for w in worlds], opts.floors, first.population, budget)
    for key in ("constraints", "feasible", "scenes", "wall_s", "frames"):
        trial.set_user_attr(key, s[key])
    names = [f"S_floor:{w.scene.name}" for w in worlds] + ["budget"]
    for name, c in zip(names, s["constraints"]):
        trial.set_constraint(name, c)
    trial.set_user_attr("trial_s", time.perf_counter() - t0)
    study.tell(trial, s["values"])
    return best_trial(complete_trials(study))


def _clock(s: float) -> str:
    s = int(round(s))
    return f"{s // 3600}:{s // 60 % 60:02d}:{s % 60:02d}" if s >= 3600 else f"{s // 60}:{s % 60:02d}"


# --------------------------------------------------------------------------- results


def atomic_write(path: Path, data: str | bytes) -> None:
    """``path`` written whole: to a temporary file beside it, then renamed over it."""
    path = Path(path)
    tmp = path.with_name(f".{path.name}.tmp{os.getpid()}")
    if isinstance(data, str):
        tmp.write_text(data)
    else:
        tmp.write_bytes(data)
    os.replace(tmp, path)


def trial_rows(study, worlds: list[World]) -> tuple[list[str], list[list]]:
    """trials.csv: one row per complete trial: its number, values, feasibility, parameters, the
    per-scene figures and its times."""
    names = [w.scene.name for w in worlds]
    head = ["trial", "quality", "population", "feasible", *[k for k in SPACE if k != "population"]]
    for n in names:
        head += [f"{n}.ga_max_p05", f"{n}.ga_max_mean", f"{n}.ratio_frames", f"{n}.S_min",
                 f"{n}.S_min_seed", f"{n}.collisions"]
    head += ["trial_s", "runs_s", "frames", "ms_per_frame"]
    rows = []
    for t in complete_trials(study):
        a = t.user_attrs
        cfg = a["config"]
        row = [t.number, t.values[0], int(t.values[1]), bool(a["feasible"]),
               *[cfg[k] for k in SPACE if k != "population"]]
        for n in names:
            sc = a["scenes"][n]
            row += [sc["p05"], sc["mean"], sc["ratio_frames"], sc["S_min"], sc["S_min_seed"],
                    sc["collisions"]]
        row += [round(a["trial_s"], 3), round(a["wall_s"], 3), a["frames"],
                round(1e3 * a["wall_s"] / max(1, a["frames"]), 4)]
        rows.append(row)
    return head, rows


def best_scene_yaml(world: World, cfg: GAConfig, trial, study, opts: TuneOptions) -> str:
    """The scene file with the best ``optimizer`` block (its robot as the file's full path, so
    that the file checks from anywhere)."""
    data = read_yaml(world.config.scene_file)
    data["robot"] = str(Path(world.config.robot_file).resolve())
    data["optimizer"] = cfg.model_dump()
    sc = trial.user_attrs["scenes"][world.scene.name]
    m = study.user_attrs["measure"]
    head = [
        f"# {world.scene.name} with the best optimizer block of amsipd tune (docs/tune.md):",
        f"# study {opts.study_name} in {opts.storage}, trial {trial.number} of "
        f"{len(complete_trials(study))} complete, feasible: {'yes' if trial.user_attrs['feasible'] else 'no'}",
        f"# GA / max on this scene: p05 {sc['p05']:.4f}, mean {sc['mean']:.4f} "
        f"({sc['ratio_frames']} frames); S of the actual arm min {sc['S_min']:.4g} (seed {sc['S_min_seed']})",
        f"# measured on {', '.join(m['scenes'])}, seeds 1-{m['seeds']}, "
        f"{'the whole path' if m['frames'] is None else str(m['frames']) + ' frames'}, every "
        f"{m['scan_every']}th frame against the global exploration",
    ]
    if opts.command:
        head.append(f"# made by: {opts.command}")
    return "\n".join(head) + "\n" + yaml.safe_dump(data, sort_keys=False)


def write_tables(study, opts: TuneOptions, worlds: list[World]) -> None:
    """trials.csv and the best scene files (after every trial)."""
    head, rows = trial_rows(study, worlds)
    buf = io.StringIO()
    w = csv.writer(buf)
    w.writerow(head)
    w.writerows(rows)
    atomic_write(opts.out / "trials.csv", buf.getvalue())
    best = best_trial(complete_trials(study))
    if best is None:
        return
    for k, world in enumerate(worlds):
        cfg = ga_config(best.user_attrs["config"], _base(world))
        text = best_scene_yaml(world, cfg, best, study, opts)
        atomic_write(opts.out / f"best-{world.scene.name}.yaml", text)
        if k == 0:
            atomic_write(opts.out / "best.yaml", text)


def write_all(study, opts: TuneOptions, worlds: list[World], elapsed_s: float, where: str) -> dict:
    """The tables, the figures and summary.json; returns the summary."""
    from optuna.trial import TrialState

    from . import figures

    write_tables(study, opts, worlds)
    trials = complete_trials(study)
    best = best_trial(trials)
    written = figures.all_figures(study, trials, best, opts.out, atomic_write)
    failed = len(study.get_trials(deepcopy=False, states=(TrialState.FAIL,)))
    summary = {
        "study": opts.study_name, "storage": str(opts.storage), "engine": where,
        "measure": study.user_attrs["measure"], "trials_complete": len(trials),
        "trials_failed": failed,
        "study_time_s": round(sum(t.user_attrs.get("trial_s", 0.0) for t in trials), 1),
        "this_session_s": round(elapsed_s, 1),
        "best": None if best is None else {
            "trial": best.number, "quality": best.values[0], "population": int(best.values[1]),
            "feasible": bool(best.user_attrs["feasible"]), "config": best.user_attrs["config"],
            "scenes": best.user_attrs["scenes"]},
        "baseline": _baseline(trials),
        "figures": [p.name for p in written],
        "command": opts.command,
    }
    atomic_write(opts.out / "summary.json", json.dumps(summary, indent=1) + "\n")
    return summary


def _baseline(trials: list) -> dict | None:
    for t in trials:
        if t.user_attrs.get("baseline"):
            return {"trial": t.number, "quality": t.values[0], "scenes": t.user_attrs["scenes"]}
    return None
