"""The study's figures, drawn from its trials: the Pareto front of quality against the
population (what a generation's size buys), the parameters' importances for the quality
(Optuna's PED-ANOVA), and the quality trial by trial."""

from __future__ import annotations

import io
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402

from .trial import SPACE  # noqa: E402

MIN_TRIALS_FOR_IMPORTANCE = 4


def _png(fig) -> bytes:
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=110)
    plt.close(fig)
    return buf.getvalue()


def pareto_front(trials: list) -> list:
    """The feasible trials no other feasible trial beats on both values (quality up,
    population down), by population."""
    feas = [t for t in trials if t.user_attrs.get("feasible")]
    front = [t for t in feas if not any(
        o.values[0] >= t.values[0] and o.values[1] <= t.values[1] and
        (o.values[0] > t.values[0] or o.values[1] < t.values[1]) for o in feas)]
    return sorted(front, key=lambda t: t.values[1])


def fig_pareto(trials: list, best) -> bytes:
    fig, ax = plt.subplots(figsize=(7, 4.5))
    feas = [t for t in trials if t.user_attrs.get("feasible")]
    infeas = [t for t in trials if not t.user_attrs.get("feasible")]
    if infeas:
        ax.scatter([t.values[1] for t in infeas], [t.values[0] for t in infeas], marker="x",
                   color="0.6", label="infeasible (S floor or budget)")
    if feas:
        ax.scatter([t.values[1] for t in feas], [t.values[0] for t in feas], color="tab:blue",
                   s=18, label="feasible")
    front = pareto_front(trials)
    if front:
        ax.step([t.values[1] for t in front], [t.values[0] for t in front], where="post",
                color="tab:red", label="Pareto front")
    for t in trials:
        if t.user_attrs.get("baseline"):
            ax.scatter([t.values[1]], [t.values[0]], marker="s", facecolors="none", s=80,
                       edgecolors="k", label=f"today's block (trial {t.number})")
    if best is not None:
        ax.scatter([best.values[1]], [best.values[0]], marker="*", s=200, color="tab:orange",
                   edgecolors="k", zorder=5, label=f"best (trial {best.number})")
    ax.set_xlabel("population (individuals evaluated per generation)")
    ax.set_ylabel("quality: worst scene's (p05 + mean) / 2 of GA / max")
    ax.set_title(f"amsipd tune: {len(trials)} trials")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8, loc="lower right")
    fig.tight_layout()
    return _png(fig)


def importances(trials: list) -> dict[str, float] | None:
    """Each parameter's importance for the quality (PED-ANOVA, normalised to sum 1), or None
    with too few trials."""
    if len(trials) < MIN_TRIALS_FOR_IMPORTANCE:
        return None
    import optuna
    from optuna.importance import PedAnovaImportanceEvaluator

    study = optuna.create_study(directions=["maximize", "minimize"])
    study.add_trials(trials)
    try:
        return optuna.importance.get_param_importances(
            study, evaluator=PedAnovaImportanceEvaluator(), target=lambda t: t.values[0])
    except (ValueError, RuntimeError, ZeroDivisionError):
        return None


def fig_importances(trials: list) -> bytes:
    fig, ax = plt.subplots(figsize=(7, 4.5))
    imp = importances(trials)
    if imp is None:
        ax.text(0.5, 0.5, f"{len(trials)} trials: too few for importances "
                f"(at least {MIN_TRIALS_FOR_IMPORTANCE})", ha="center", va="center")
        ax.set_axis_off()
    else:
        names = [k for k in SPACE if k in imp]
        names.sort(key=lambda k: imp[k])
        ax.barh(names, [imp[k] for k in names], color="tab:blue")
        ax.set_xlabel("importance for the quality (PED-ANOVA, sum 1)")
        ax.grid(axis="x", alpha=0.3)
    ax.set_title(f"parameter importances, {len(trials)} trials")
    fig.tight_layout()
    return _png(fig)


def fig_history(trials: list) -> bytes:
    fig, ax = plt.subplots(figsize=(7, 3.5))
    xs = [t.number for t in trials]
    ax.scatter(xs, [t.values[0] for t in trials], s=14,
               c=["tab:blue" if t.user_attrs.get("feasible") else "0.6" for t in trials])
    best, run = None, []
    for t in trials:
        if t.user_attrs.get("feasible") and (best is None or t.values[0] > best):
            best = t.values[0]
        run.append(float("nan") if best is None else best)
    ax.step(xs, run, where="post", color="tab:red", label="best feasible so far")
    ax.set_xlabel("trial")
    ax.set_ylabel("quality")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8, loc="lower right")
    fig.tight_layout()
    return _png(fig)


def all_figures(study, trials: list, best, out: Path, write) -> list[Path]:
    """pareto.png, importances.png and history.png in ``out``, each written whole by ``write``."""
    files = []
    for name, data in (("pareto.png", fig_pareto(trials, best)),
                       ("importances.png", fig_importances(trials)),
                       ("history.png", fig_history(trials))):
        path = Path(out) / name
        write(path, data)
        files.append(path)
    return files
