"""Evaluation over a population of twin subjects: E and C as mean, spread and interval.

One subject of a study is the twin profile (``realistic`` by default, see
:data:`imututorial.twin.config.PROFILES`) with a seed of its own: subject ``i`` of a study with
seed ``s`` gets ``numpy.random.SeedSequence(s).spawn(...)[i]``, so its draws (body, placement,
soft tissue, noise) do not depend on how many subjects the study has, which other subjects run,
or on how many workers run them. Each subject goes through the paper's Section-4 pipeline
(:func:`imututorial.pipelines.reproduce.twin_dataset`,
:func:`~imututorial.pipelines.reproduce.reproduce`,
:func:`~imututorial.pipelines.reproduce.truth_errors`): E and C against the Vicon wrist (what the
paper
reports) and against the twin's true wrist joint centre. :func:`evaluate` runs the subjects
serially, in parallel with joblib on one machine, or on a Dask distributed scheduler, and
:func:`summarize` reports mean, standard deviation and the 95 % confidence interval of the mean
(Student t) across subjects, per method and run. The chapters' comparison
(:func:`compare_methods`) judges pairs of methods with paired t tests, Holm-corrected
(:func:`holm`) over a family of comparisons fixed in advance, and :func:`twin_vs_paper` sets
the paper's Table 1 beside the population's prediction interval for one subject
(:func:`prediction_interval`).

>>> from imututorial.pipelines.population import evaluate, write_population
>>> study = evaluate("realistic", subjects=4, methods=["m1"], runs=["L_EF"])  # doctest: +SKIP
>>> write_population(study, "_build/population")                             # doctest: +SKIP
"""

from __future__ import annotations

from pathlib import Path

# Besides ``__all__``, as before the split (the ``X as X`` imports): the cache's format, the
# verdicts' family-wise error rate, the per-subject table's subject columns
# (:mod:`imututorial.pipelines.budget` reads them) and the figure.
from . import _chapters, _evaluate
from ._cache import CACHE_FORMAT as CACHE_FORMAT
from ._cache import code_fingerprint
from ._chapters import compare_methods
from ._compare import MethodComparison, Standing
from ._evaluate import PopulationResult, evaluate, evaluate_subject
from ._paper import TwinVsPaper, twin_vs_paper
from ._stats import ALPHA as ALPHA
from ._stats import format_p, holm, prediction_interval, summarize
from ._subjects import SUBJECT_COLUMNS as SUBJECT_COLUMNS
from ._subjects import memory_dataset, subject_config, subject_seed
from ._write import plot_population as plot_population
from ._write import write_population

# The public data: the parts define it, its documentation is here (autodoc reads the docs of
# a module's data from that module's own source).

#: What a wrist estimate is compared with — the Vicon wrist cluster (the paper's E and C, with
#: the cluster's soft-tissue motion, placement and lag) or the twin's true wrist joint centre.
REFERENCES: tuple[str, ...] = _evaluate.REFERENCES

#: Subjects of the population every method chapter shows (:func:`compare_methods`): enough
#: for a paired test and a prediction interval to say something (t(0.975, 9) = 2.26 against
#: 4.30 with 3 subjects), few enough that the book computes it once per build within its
#: time budget; the full study is ``imututorial evaluate --subjects 20``.
CHAPTER_SUBJECTS: int = _chapters.CHAPTER_SUBJECTS

#: Slow and fast repetitions per run in the chapters' population (the paper has 7 and 2).
CHAPTER_REPETITIONS: tuple[int, int] = _chapters.CHAPTER_REPETITIONS

#: Parameter presets of the chapters' comparison; the ``oracle`` preset comes on top, for the
#: methods that have one.
CHAPTER_PRESETS: tuple[str, ...] = _chapters.CHAPTER_PRESETS

#: Where the chapters keep the cache of :func:`compare_methods` — ``_build/population-cache``
#: of the checkout, relative to ``book/`` (where the chapters execute). ``make book`` and ``make
#: test`` empty it before building, so that the book computes its population once per build.
CHAPTER_CACHE_DIR: Path = _chapters.CHAPTER_CACHE_DIR

__all__ = [
    "CHAPTER_CACHE_DIR",
    "CHAPTER_PRESETS",
    "CHAPTER_REPETITIONS",
    "CHAPTER_SUBJECTS",
    "REFERENCES",
    "MethodComparison",
    "PopulationResult",
    "Standing",
    "TwinVsPaper",
    "code_fingerprint",
    "compare_methods",
    "evaluate",
    "evaluate_subject",
    "format_p",
    "holm",
    "memory_dataset",
    "prediction_interval",
    "subject_config",
    "subject_seed",
    "summarize",
    "twin_vs_paper",
    "write_population",
]
