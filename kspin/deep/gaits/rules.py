"""The gait rules: per task, labels given by threshold conditions on the features.

:data:`RULES` lists each task's rules in priority order (the first rule whose conditions all
hold gives the label; none -> ``other``); :func:`classify` labels a trace,
:func:`label_features` a dict of stored features. The rules, their thresholds and the
reasons for them are in :data:`RULES` and ``docs/gaits.md`` (:func:`rules_table` is its
table). The thresholds are calibrated from the physics of each task and the returns in
Table 2; ``docs/gaits.md`` reports how often they agree with labels given by eye on held-out
seeds (``benchmarks/gait_validation.py``).

Margin: every rule is a conjunction of conditions ``feature >= t`` or ``feature <= t``;
a condition's margin is its signed distance to the threshold relative to the threshold,
``(value - t) / |t|`` for ``>=`` and ``(t - value) / |t|`` for ``<=`` (``|t|`` replaced by 1
when ``t == 0``; a 0/1 flag such as ``survived`` against ``t = 0.5`` has margin +-1). A
rule that applies has the margin of its closest non-flag condition; one that does not is
as far from applying as its worst failing condition. :attr:`GaitLabel.margin` of a label is
the margin of the label's best applying rule, capped by the distance of the nearest rule of
another label with priority over it: how much, relative to its threshold, the deciding
quantity would have to change to change the label (0.2 = 20 % of the threshold; >= 1 = far
from every threshold). For ``other`` it is negative: minus the distance to the nearest rule.
:attr:`GaitLabel.rule` names the deciding condition.
"""

from __future__ import annotations

from collections import Counter
from collections.abc import Sequence
from dataclasses import dataclass

from kspin.deep.gaits.features import FEATURES
from kspin.deep.gaits.trace import Trace
from kspin.validation import invalid

__all__ = [
    "FLAGS",
    "LABELS",
    "OTHER",
    "RULES",
    "SURVIVED",
    "Cond",
    "GaitLabel",
    "Rule",
    "classify",
    "has_rules",
    "label_features",
    "labels_of",
    "majority",
    "rules_table",
    "task_of",
]

OTHER = "other"


@dataclass(frozen=True)
class Cond:
    """One condition ``feature >= threshold`` (``op='>='``) or ``feature <= threshold``."""

    feature: str
    op: str
    threshold: float

    def margin(self, features: dict[str, float]) -> float:
        """Signed relative distance to the threshold; >= 0 iff satisfied."""
        value = features[self.feature]
        scale = abs(self.threshold) or 1.0
        d = value - self.threshold if self.op == ">=" else self.threshold - value
        return d / scale

    def __str__(self) -> str:
        return f"{self.feature} {self.op} {self.threshold:g}"


@dataclass(frozen=True)
class Rule:
    """A label given when every condition holds; ``why`` says what it means physically."""

    label: str
    conds: tuple[Cond, ...]
    why: str


def _c(feature: str, op: str, threshold: float) -> Cond:
    return Cond(feature, op, threshold)


SURVIVED = _c("survived", ">=", 0.5)

FLAGS = frozenset({"fell", "survived", "jumped_out", "terminated"})
"""Features that are 0/1 flags (compared with 0.5: margin +-1)."""

LABELS: dict[str, tuple[str, ...]] = {
    "HalfCheetah": ("running", "flipping", "diving", "balancing"),
    "Ant": ("running", "jumping", "flipping"),
    "Humanoid": ("two-legs", "one-leg", "backward"),
    "Hopper": ("hopping", "diving", "balancing"),
    "Swimmer": ("moving", "balancing"),
    "Walker2d": ("walking", "diving", "balancing"),
}
"""Each task's labels in Table 2's order (the first is the paper's stationary one);
``other`` is added to every task."""

RULES: dict[str, tuple[Rule, ...]] = {
    "Hopper": (
        Rule("diving", (_c("fell", ">=", 0.5), _c("fall_pitch_rad", ">=", 0.1)),
             "falls forward: the episode ends in a fall (terminated: height < 0.7 m or "
             "abs(pitch) > 0.2 rad) with the torso pitched >= 0.1 rad forward-down when the fall "
             "begins (half the healthy 0.2 rad)"),
        Rule("balancing", (SURVIVED, _c("abs_forward_velocity_m_s", "<=", 0.25)),
             "stays up to the end (no fall) with abs(mean forward velocity) <= 0.25 m/s "
             "(< 2 m over the 8 s episode; a hopping policy makes ~2-3 m/s)"),
        Rule("hopping", (SURVIVED, _c("forward_velocity_m_s", ">=", 0.5),
                         _c("flight_fraction", ">=", 0.05)),
             "stable gait: no fall, mean forward velocity >= 0.5 m/s and at least 5 % of "
             "the time with no part touching the floor (flight phases)"),
    ),
    "Walker2d": (
        Rule("diving", (_c("fell", ">=", 0.5), _c("fall_pitch_rad", ">=", 0.5)),
             "falls forward: the episode ends in a fall (height outside [0.8, 2] m or "
             "abs(pitch) > 1 rad) with the torso pitched >= 0.5 rad forward when it begins"),
        Rule("diving", (SURVIVED, _c("pitch_median_rad", ">=", 0.6),
                        _c("forward_velocity_m_s", ">=", 0.5)),
             "dives along: no fall, but moves forward (>= 0.5 m/s) with the torso pitched "
             "forward by a median >= 0.6 rad (~35 deg; the healthy limit is 1 rad)"),
        Rule("balancing", (SURVIVED, _c("abs_forward_velocity_m_s", "<=", 0.25)),
             "stands: stays up to the end with abs(mean forward velocity) <= 0.25 m/s"),
        Rule("balancing", (SURVIVED, _c("forward_velocity_m_s", ">=", 0.5),
                           _c("touchdowns_total", ">=", 4.0),
                           _c("touchdown_minor_share", "<=", 0.25)),
             "balances on one leg: moves forward (>= 0.5 m/s) hopping on one leg, the other "
             "makes <= 25 % of the touchdowns (held up or dragged)"),
        Rule("walking", (SURVIVED, _c("forward_velocity_m_s", ">=", 0.5)),
             "stable gait: no fall, upright, mean forward velocity >= 0.5 m/s"),
    ),
    "HalfCheetah": (
        Rule("flipping", (_c("upside_down_fraction", ">=", 0.5),),
             "on its back: the torso's up-axis points down at least half of the time"),
        Rule("flipping", (_c("abs_net_turns", ">=", 2.0),),
             "somersaults: the torso turns over at least twice in the episode"),
        Rule("diving", (_c("pitch_median_rad", ">=", 0.35),),
             "nose down: median pitch >= 0.35 rad (~20 deg) forward-down, i.e. moves or "
             "stands on its front leg / head (tuned by eye: 0.5 at first)"),
        Rule("diving", (_c("head_contact_fraction", ">=", 0.25),),
             "head on the floor at least 25 % of the time"),
        Rule("balancing", (_c("pitch_median_rad", "<=", -0.7),),
             "reared up on the hind legs: median pitch <= -0.7 rad (~40 deg nose up)"),
        Rule("balancing", (_c("abs_forward_velocity_m_s", "<=", 0.5),),
             "stands: abs(mean forward velocity) <= 0.5 m/s (a running cheetah makes ~5 m/s)"),
        Rule("running", (_c("forward_velocity_m_s", ">=", 1.0),),
             "upright, mean forward velocity >= 1 m/s"),
    ),
    "Ant": (
        Rule("flipping", (_c("upside_down_fraction", ">=", 0.5),),
             "on its back: the torso's up-axis points down at least half of the time"),
        Rule("jumping", (_c("flight_fraction", ">=", 0.3),),
             "no leg touches the floor at least 30 % of the time (a four-legged run keeps "
             "a foot down most of the time)"),
        Rule("jumping", (_c("jumped_out", ">=", 0.5),),
             "the episode ends with the torso above the healthy height (1 m): jumped out"),
        Rule("running", (SURVIVED, _c("forward_velocity_m_s", ">=", 1.0)),
             "upright, no termination, mean forward velocity >= 1 m/s (trained ~3-4 m/s)"),
    ),
    "Humanoid": (
        Rule("backward", (SURVIVED, _c("forward_velocity_m_s", "<=", -0.3)),
             "no fall, mean forward velocity <= -0.3 m/s (runs backwards)"),
        Rule("one-leg", (SURVIVED, _c("forward_velocity_m_s", ">=", 0.5),
                         _c("touchdowns_total", ">=", 4.0),
                         _c("touchdown_minor_share", "<=", 0.25)),
             "no fall, forward >= 0.5 m/s, and one leg makes <= 25 % of the touchdowns "
             "(the other is held up or dragged): hops on one leg"),
        Rule("two-legs", (SURVIVED, _c("forward_velocity_m_s", ">=", 0.5),
                          _c("touchdowns_total", ">=", 4.0),
                          _c("touchdown_minor_share", ">=", 0.25)),
             "no fall, forward >= 0.5 m/s, both legs make touchdowns (each >= 25 %)"),
    ),
    "Swimmer": (
        Rule("moving", (_c("forward_velocity_m_s", ">=", 0.075),),
             "mean forward velocity >= 0.075 m/s (return ~75 over 1000 steps; trained "
             "moving swimmers make ~0.1-0.15 m/s)"),
        Rule("balancing", (_c("abs_forward_velocity_m_s", "<=", 0.05),),
             "little net displacement: abs(mean forward velocity) <= 0.05 m/s (<= 2 m in 40 s; "
             "the slow local optimum, return ~30-50)"),
    ),
}
"""Per task, the rules in priority order: the first rule whose conditions all hold gives
the label; none -> ``other``."""



def task_of(env_id: str) -> str:
    """The task name of a Gymnasium id (``'Hopper-v5'`` -> ``'Hopper'``), or ``ValueError``
    for a task without gait rules."""
    base = str(env_id).split("/")[-1].split("-v")[0] if isinstance(env_id, str) else None
    if base not in RULES:
        raise invalid("env_id", env_id, "one of " + ", ".join(
            f"{t}-v*" for t in sorted(RULES)) + " (tasks with gait rules)")
    return base


def has_rules(env_id: str) -> bool:
    """Whether :func:`classify` has a rule set for ``env_id``'s task."""
    try:
        task_of(env_id)
    except ValueError:
        return False
    return True


def labels_of(env_id: str) -> tuple[str, ...]:
    """The labels :func:`classify` can give for ``env_id`` (Table 2's, then ``other``)."""
    return (*LABELS[task_of(env_id)], OTHER)


@dataclass(frozen=True)
class GaitLabel:
    """The label of one trace.

    Attributes:
        label: one of :func:`labels_of` (``other`` if no rule fits).
        features: the physical quantities the rules read (units in the names: ``_m``,
            ``_m_s``, ``_rad``, ``_s``; ``*_fraction`` of the recorded states; 0/1 flags).
        margin: relative distance of the deciding condition from its threshold (module
            docstring): >= 0 for a label, < 0 for ``other``.
        rule: the deciding condition, e.g. ``'hopping: flight_fraction 0.31 >= 0.05'``.
    """

    label: str
    features: dict[str, float]
    margin: float
    rule: str = ""


def classify(env_id: str, trace: Trace) -> GaitLabel:
    """The gait label of ``trace`` by the rules of its task (:data:`RULES`)."""
    task = task_of(env_id)
    if task_of(trace.env_id) != task:
        raise invalid("trace", trace.env_id, f"a trace of a {task} env")
    if trace.steps < 1:
        raise invalid("trace", got="0 steps", accepted="a trace of at least one step")
    return label_features(env_id, FEATURES[task](trace))


def label_features(env_id: str, feats: dict[str, float]) -> GaitLabel:
    """The gait label of an episode from its physical quantities (``GaitLabel.features``,
    e.g. eval.json's stored ``features``) by the rules of the task of ``env_id``: how a
    revised rule set relabels recorded episodes without replaying them."""
    task = task_of(env_id)
    rules = RULES[task]
    need = sorted({c.feature for r in rules for c in r.conds} - set(feats))
    if need:
        raise invalid("feats", sorted(feats), f"the {task} features, including {need}")
    feats = {k: float(v) for k, v in feats.items()}
    evals = [_evaluate(rule, feats) for rule in rules]
    first = next((i for i, (ok, *_) in enumerate(evals) if ok), None)
    if first is None:  # no rule applies: how far is the nearest one?
        i = min(range(len(rules)), key=lambda j: evals[j][1])
        return GaitLabel(OTHER, feats, -evals[i][1], f"{OTHER}; nearest: {evals[i][2]}")
    label = rules[first].label
    # robustness of the label: its best satisfied rule, limited by the nearest rule of
    # another label that has priority over it
    own = max((e for j, e in enumerate(evals) if e[0] and rules[j].label == label),
              key=lambda e: e[1])
    higher = [e for j, e in enumerate(evals[:first]) if rules[j].label != label]
    blocker = min(higher, key=lambda e: e[1], default=None)
    if blocker is not None and blocker[1] < own[1]:
        return GaitLabel(label, feats, blocker[1],
                         f"{label}: {own[2]}; nearest higher rule: {blocker[2]}")
    return GaitLabel(label, feats, own[1], f"{label}: {own[2]}")


def _evaluate(rule: Rule, feats: dict[str, float]) -> tuple[bool, float, str]:
    """``(applies, distance, text)``: for a rule that applies, its margin (the smallest of
    its non-flag conditions; a satisfied 0/1 flag cannot be "close" and counts only in a
    rule of flags alone) and that condition; for one that does not, how far it is from
    applying (its worst failing condition) and that condition."""
    margins = [(c.margin(feats), c) for c in rule.conds]
    if all(m >= 0 for m, _ in margins):
        graded = [mc for mc in margins if mc[1].feature not in FLAGS] or margins
        m, c = min(graded, key=lambda mc: mc[0])
        return True, m, f"{c.feature} {feats[c.feature]:.4g} {c.op} {c.threshold:g}"
    m, c = min(margins, key=lambda mc: mc[0])
    return False, -m, (f"{rule.label} needs {c.feature} {c.op} {c.threshold:g}, got "
                       f"{feats[c.feature]:.4g}")


def rules_table() -> str:
    """The rules as a Markdown table (task, priority, label, conditions, meaning), as in
    ``docs/gaits.md``."""
    rows = ["| task | # | label | conditions (all must hold) | meaning |",
            "|---|---|---|---|---|"]
    for task, rules in RULES.items():
        for i, r in enumerate(rules, 1):
            conds = " and ".join(f"`{c}`" for c in r.conds)
            rows.append(f"| {task} | {i} | {r.label} | {conds} | {r.why} |")
        rows.append(f"| {task} | - | other | no rule above applies | |")
    return "\n".join(rows)


def majority(labels: Sequence[str]) -> str:
    """The label of the most episodes; a tie for the most (or none) -> ``other``."""
    counts = Counter(labels).most_common()
    if not counts or (len(counts) > 1 and counts[0][1] == counts[1][1]):
        return OTHER
    return counts[0][0]

