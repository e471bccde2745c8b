"""The method chapters' population section: one call gives what a chapter shows and glues.

Every method chapter ends its body with the same section, "Beside the other methods, over a
population": the one population of twin subjects that
:func:`imututorial.pipelines.population.compare_methods` evaluates once per build (cached in
``_build/population-cache``), shown from the chapter's method. :func:`population_section`
returns that section for a paper method (the tables, in order, and the values the prose
glues: ``pc_n``, ``pc_slow``, ``pc_fast``, ``pc_failures``, ``pc_<label>_<preset>`` for each
focus method and preset, and ``pc_oracle`` when the method has an oracle preset);
:func:`paired_section` returns method 6's (a method beyond the paper beside the paper method
whose filter it smooths: ``pm6_*``). A chapter shows it and glues its values::

    section = population_section("m1", cache_dir=CHAPTER_CACHE_DIR)
    pop = section.comparison
    section.show()
    for glue_name, glue_text in section.glue.items():
        glue(glue_name, glue_text, display=False)
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import pandas as pd

from imututorial.methods import METHODS
from imututorial.pipelines.population import (
    CHAPTER_CACHE_DIR,
    MethodComparison,
    compare_methods,
)

__all__ = ["PopulationSection", "paired_section", "population_section"]


@dataclass(frozen=True)
class PopulationSection:
    """What a chapter's population section shows and glues.

    Attributes
    ----------
    comparison
        The evaluation (:class:`~imututorial.pipelines.population.MethodComparison`), for the
        chapter's own further use (``pop.failures``).
    header
        The line that says what was evaluated, and whether it was read back from the cache.
    tables
        ``(title, table)`` in the order shown; a title of None shows the table alone.
    glue
        Name and text of every value the chapter's prose glues, in order.
    """

    comparison: MethodComparison
    header: str
    tables: tuple[tuple[str | None, pd.DataFrame], ...]
    glue: dict[str, str]

    def show(self) -> None:
        """Print the header and display the tables (with their titles) in a notebook."""
        from IPython.display import display  # the notebook's display, only in a chapter

        print(self.header)
        for title, table in self.tables:
            if title is not None:
                print(title)
            display(table)


def _header(pop: MethodComparison, extra: str = "") -> str:
    slow, fast = pop.settings["repetitions"]
    how = "read back from this build's cache" if pop.cached else "computed here"
    return (
        f"{pop.n} subjects, runs {', '.join(pop.settings['runs'])} with {slow} slow "
        f"and {fast} fast repetitions; {extra}{how} ({pop.seconds:.0f} s of computation)"
    )


def population_section(
    focus: str | Sequence[str], *, cache_dir: str | Path | None = CHAPTER_CACHE_DIR, **settings
) -> PopulationSection:
    """The population section of a paper method's chapter.

    Parameters
    ----------
    focus
        Registry name(s) of the chapter's method(s) (``"m1"``, ``["m3-pure", "m3-perfect"]``),
        passed to :func:`~imututorial.pipelines.population.compare_methods` with its chapter
        defaults.
    cache_dir
        As in :func:`~imututorial.pipelines.population.compare_methods` (default the book's
        cache, relative to ``book/`` where the chapters execute).
    **settings
        Passed on to :func:`~imututorial.pipelines.population.compare_methods` (the chapters
        pass none: its chapter defaults).

    Returns
    -------
    PopulationSection
        Tables: E and C against the Vicon wrist and against the true wrist (mean ± sd), each
        focus method's standing per preset (each subject's E against the true wrist averaged
        over the runs, and the paired difference to every other method with its 95 % t
        interval), and, when a focus method has an oracle preset, the oracle preset apart.
        Glue: ``pc_<label>_<preset>`` (each standing in words, ``-`` as ``_``), ``pc_oracle``
        (with an oracle), ``pc_n``, ``pc_slow``, ``pc_fast`` and ``pc_failures``.
    """
    names = [focus] if isinstance(focus, str) else list(focus)
    pop = compare_methods(names, cache_dir=cache_dir, **settings)
    slow, fast = pop.settings["repetitions"]
    labels = [METHODS[n].label for n in names]
    standing = {
        (label, preset): pop.standing(label, preset=preset)
        for label in labels
        for preset in pop.settings["presets"]
    }
    # each subject's E against the true wrist averaged over the runs, and the paired difference
    # (other method minus this one) with its 95 % t interval
    standings = pd.concat(
        {key: st.table for key, st in standing.items()}, names=["method", "preset", "vs"]
    ).round(1)
    tables = [
        (
            "E (mm) and C against the Vicon wrist (the paper's indices), mean ± sd:",
            pop.table("vicon"),
        ),
        ("E (mm) and C against the true wrist, mean ± sd:", pop.table("truth")),
        (None, standings),
    ]
    glue = {
        f"pc_{label}_{preset}".replace("-", "_"): st.describe()
        for (label, preset), st in standing.items()
    }
    oracle = [n for n in names if n in pop.settings["oracle"]]
    if oracle:
        tables.append(
            (
                "the oracle preset apart (E against the true wrist, mm, mean ± sd):",
                pop.oracle_table(),
            )
        )
        glue["pc_oracle"] = pop.describe_oracle(METHODS[oracle[0]].label)
    glue.update(pc_n=f"{pop.n}", pc_slow=f"{slow}", pc_fast=f"{fast}")
    glue["pc_failures"] = f"{len(pop.failures)}"
    return PopulationSection(pop, _header(pop), tuple(tables), glue)


def paired_section(
    focus: str = "m6",
    against: tuple[str, str] = ("m4", "paper"),
    *,
    prefix: str = "pm6",
    cache_dir: str | Path | None = CHAPTER_CACHE_DIR,
    **settings,
) -> PopulationSection:
    """The population section of a method beyond the paper: beside one paper method and
    preset, subject by subject, against the true wrist.

    Parameters
    ----------
    focus
        Registry name of the method beyond the paper (it runs its own default preset,
        ``settings["beyond"]``).
    against
        Registry name and preset of the paper method to pair it with (method 6's offline
        preset smooths method 4's paper filter).
    prefix
        Prefix of the glued names.
    cache_dir, settings
        As in :func:`population_section`.

    Returns
    -------
    PopulationSection
        Tables: E and C against the true wrist with the methods beyond the paper, and the
        paired difference per subject
        (:meth:`~imututorial.pipelines.population.MethodComparison.paired`). Glue (each name after
        ``prefix_``): ``n``, ``slow``, ``fast``, ``subjects``, the two means (``m4``,
        ``m6``: ``m`` and each label), ``diff``, ``diff_ci``, ``describe`` and ``failures``.
    """
    pop = compare_methods(focus, cache_dir=cache_dir, **settings)
    slow, fast = pop.settings["repetitions"]
    mine = pop.settings["beyond"][focus]
    a, b = METHODS[against[0]].label, METHODS[focus].label
    pair = pop.paired(a, against[1], b, mine, reference="truth")
    tables = (
        (
            f"E (mm) and C against the true wrist, mean ± sd (method {b} after the paper's "
            "methods):",
            pop.table("truth", beyond=True),
        ),
        (
            f"per subject, method {a} ({against[1]}) − method {b} ({mine}), E against the true "
            "wrist (mm):",
            pair.rename(columns={"a": f"method {a}", "b": f"method {b}"}).round(1),
        ),
    )
    avg = pair.loc["mean of runs"]
    values = {
        "n": f"{pop.n}",
        "slow": f"{slow}",
        "fast": f"{fast}",
        "subjects": f"{int(avg.n)}",
        f"m{a}": f"{avg.a:.1f}",
        f"m{b}": f"{avg.b:.1f}",
        "diff": f"{avg.diff_mean:.1f}",
        "diff_ci": f"{avg.diff_lo:.1f} to {avg.diff_hi:.1f}",
        "describe": pop.describe_paired(a, against[1], b, mine),
        "failures": f"{len(pop.failures)}",
    }
    glue = {f"{prefix}_{name}": value for name, value in values.items()}
    return PopulationSection(pop, _header(pop), tables, glue)
