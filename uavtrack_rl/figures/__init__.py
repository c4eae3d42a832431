"""The paper's figures from experiment runs: ``python -m uavtrack_rl.figures NAME MULTIRUN_DIR --out DIR``.

One function per figure (:mod:`uavtrack_rl.figures.paper`), reading the ``results.json`` of one
multirun folder (:mod:`uavtrack_rl.figures.runs`) and aggregating over seeds
(:mod:`uavtrack_rl.figures.stats`). ``python -m uavtrack_rl.figures all ROOT --out DIR`` draws every
experiment found under ROOT. Every figure can also be redrawn from the CSV it wrote, which holds the
per-seed values: ``python -m uavtrack_rl.figures NAME --from-csv DIR/NAME.csv --out DIR``, or
``all --from-csv DIR``.
"""

from uavtrack_rl.figures.paper import FIGURES, redraw_from_csv
from uavtrack_rl.figures.runs import MultirunError, Run, find_multiruns, load_multirun

__all__ = ["FIGURES", "MultirunError", "Run", "draw", "draw_all", "find_multiruns", "load_multirun",
           "redraw_all", "redraw_from_csv"]


def draw(name: str, multirun_dir, out) -> list:
    """Draw figure ``name`` from ``multirun_dir`` into ``out``; returns the written paths.

    Raises :class:`MultirunError` (one-line message) for an unknown name or a missing, partial or
    mixed multirun.
    """
    from pathlib import Path

    if name not in FIGURES:
        raise MultirunError(f"unknown figure {name!r}: must be one of {sorted(FIGURES)} or 'all'")
    function, readable = FIGURES[name]
    runs = load_multirun(multirun_dir, readable)
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    return function(runs, out)


def draw_all(root, out, log=print) -> tuple[dict, dict]:
    """Draw every figure whose experiment has a multirun folder under ``root`` (the newest one where
    there are several; Table IV and Fig. 12 stand in for each other, as they are the same runs).
    Returns ``({name: paths}, {name: message})`` for the figures drawn and those that were not."""
    found = find_multiruns(root)
    drawn, failed = {}, {}
    for name, (_, readable) in FIGURES.items():
        candidates = [d for exp in readable for d in found.get(exp, [])]
        own = found.get(name, [])
        if not candidates:
            failed[name] = f"{name}: no multirun of {' or '.join(readable)} under {root}"
            log(failed[name])
            continue
        source = own[-1] if own else candidates[-1]
        if len(own) > 1:
            log(f"{name}: {len(own)} multiruns under {root}; drawing the newest, {source}")
        elif not own:
            log(f"{name}: drawn from {source} (the same runs)")
        _draw_one(name, lambda: draw(name, source, out), drawn, failed, log)
    return drawn, failed


def redraw_all(folder, out, log=print) -> tuple[dict, dict]:
    """Redraw every figure whose CSV (``NAME.csv``) is in ``folder`` (:func:`redraw_from_csv`).
    Returns ``({name: paths}, {name: message})`` for the figures drawn and those that were not."""
    from pathlib import Path

    drawn, failed = {}, {}
    for name in FIGURES:
        path = Path(folder) / f"{name}.csv"
        if not path.is_file():
            failed[name] = f"{name}: no {path}"
            log(failed[name])
            continue
        _draw_one(name, lambda: redraw_from_csv(name, path, out), drawn, failed, log)
    return drawn, failed


def _draw_one(name, make, drawn: dict, failed: dict, log) -> None:
    """``drawn[name] = make()``, or the one-line reason in ``failed[name]``; logs either."""
    try:
        drawn[name] = make()
        log(f"{name}: wrote {', '.join(p.name for p in drawn[name])}")
    except MultirunError as err:
        failed[name] = str(err)
        log(str(err))
