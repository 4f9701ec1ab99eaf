"""What a trained MuJoCo policy does: rule-based gait labels ("policy types", paper Table 2).

The paper (Sec. 2.2, 5.4, Fig. 2, Table 2; Appx. B.2, Table 4) counts, per task and
algorithm, how many of 20 seeds converged to each policy type; the authors classified
rendered videos by eye. Here a test episode is recorded (:func:`record_trace`: MuJoCo state
per step), reduced to a few physical quantities (forward velocity, torso pitch and height,
time upside down, flight phases, which legs touch the floor, whether and how the robot
fell) and labelled by explicit threshold rules (:func:`classify`). A trace that fits no
rule is labelled ``other``, never forced into a paper label. :func:`label_seed` labels
several test episodes of one seed and takes the majority; ``python -m kspin.deep.gaits
RUN_DIR`` (:func:`label_run`) writes the labels of a finished run into its ``eval.json``.

One module a job, each importing only the ones below it:

* :mod:`kspin.deep.gaits.trace`: recording an episode (:class:`Trace`, :func:`record_trace`);
* :mod:`kspin.deep.gaits.features`: the per-task physical quantities of a trace
  (:data:`FEATURES`; the conventions: forward, pitch, upside down);
* :mod:`kspin.deep.gaits.rules`: the rule table (:data:`RULES`, :data:`LABELS`) and the
  classification with its margin (:func:`classify`, :func:`label_features`);
* :mod:`kspin.deep.gaits.labelling`: the test episodes of a seed (:func:`label_seed`), a
  finished run's seeds into its eval.json (:func:`label_run`), relabelling stored features
  (:func:`relabel_record`);
* :mod:`kspin.deep.gaits.cli`: the command line ``python -m kspin.deep.gaits`` /
  ``kspin-gaits`` (:func:`main`).
"""

from __future__ import annotations

from kspin.deep.gaits.cli import count_table, main
from kspin.deep.gaits.features import FEATURES
from kspin.deep.gaits.labelling import label_eval, label_run, label_seed, relabel_record
from kspin.deep.gaits.rules import (
    FLAGS,
    LABELS,
    OTHER,
    RULES,
    SURVIVED,
    Cond,
    GaitLabel,
    Rule,
    classify,
    has_rules,
    label_features,
    labels_of,
    majority,
    rules_table,
    task_of,
)
from kspin.deep.gaits.trace import FORMAT, Trace, record_trace

__all__ = [
    "FEATURES",
    "FLAGS",
    "FORMAT",
    "LABELS",
    "OTHER",
    "RULES",
    "SURVIVED",
    "Cond",
    "GaitLabel",
    "Rule",
    "Trace",
    "classify",
    "count_table",
    "has_rules",
    "label_features",
    "label_eval",
    "label_run",
    "label_seed",
    "labels_of",
    "main",
    "majority",
    "record_trace",
    "relabel_record",
    "rules_table",
    "task_of",
]
