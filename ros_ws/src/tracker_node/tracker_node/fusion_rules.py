"""The fusion rules a team can run, in one table.

Each entry names the tracker's fuse function and the fused-covariance model the base station's
MISDP assumes for the rule: ``'geometric'`` (GMF: the fused information is the weighted sum of
the neighbours' information, the paper's GMC variants) or ``'arithmetic'`` (AMF: the fused
covariance is the weighted sum of the neighbours' covariances, the AMC variants).

To add a rule: subclass :class:`~tracker_node.association.FusionRule`, wrap it in a function with
the signature of :func:`~tracker_node.gmf.gmf_fuse_tgcs`, and add one entry to :data:`RULES`.
The tracker, the headless engine, the nodes' parameters, the scripts' ``--fusion`` choices and
the base station all read this table.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Callable, Dict, Tuple

from tracker_node.amf import amf_fuse_tgcs
from tracker_node.gmf import gmf_fuse_tgcs

MODELS = ('geometric', 'arithmetic')


@dataclass(frozen=True)
class FusionRuleSpec:
    """One fusion rule: its fuse function and the base station's covariance model for it.

    Attributes
    ----------
    fuse : callable
        ``fuse(own, own_weight, neighbours, gate, reserve) -> (fused, used)``, as
        :func:`~tracker_node.gmf.gmf_fuse_tgcs`.
    model : {'geometric', 'arithmetic'}
        Which MISDP family (GMC or AMC) models the rule's fused covariance.
    description : str
        One line for help texts.
    """

    fuse: Callable[..., tuple]
    model: str
    description: str

    def __post_init__(self) -> None:
        if self.model not in MODELS:
            raise ValueError(f'model: expected one of {MODELS}, got {self.model!r}')


RULES: Dict[str, FusionRuleSpec] = {
    'gmf': FusionRuleSpec(gmf_fuse_tgcs, 'geometric', 'geometric mean fusion (generalised covariance intersection)'),
    'amf': FusionRuleSpec(amf_fuse_tgcs, 'arithmetic', 'arithmetic mean fusion'),
}

#: The built-in rule names, in table order.
NAMES: Tuple[str, ...] = tuple(RULES)


def names() -> Tuple[str, ...]:
    """The rule names now in :data:`RULES` (an entry added at run time included)."""
    return tuple(RULES)


def rule(name: str) -> FusionRuleSpec:
    """The entry of ``name``; ValueError naming the known rules if there is none."""
    try:
        return RULES[name]
    except (KeyError, TypeError):
        raise ValueError(f'fusion: unknown rule {name!r}, expected one of {names()}') from None


__all__ = ['FusionRuleSpec', 'RULES', 'NAMES', 'MODELS', 'names', 'rule']
