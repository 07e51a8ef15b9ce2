"""Ablation variants (docs/model.md §10): the full model with mechanisms switched off, by name.

A variant is a bit mask of the mechanisms it switches off. Both step loops read it once per run and
skip the switched-off parts (a predictable branch each), so the full model (mask 0) runs as before.
"""

from __future__ import annotations

from agent._errors import ConfigError
from agent._text import did_you_mean

NO_STM = 1
"""§10.1: nothing enters the short-term memory, so its lookups return 0."""
NO_LTM = 2
"""§10.2: nothing enters the long-term memory, so its lookups return 0."""
NO_ATTENTION_LEARNING = 4
"""§10.4: the attention weights are never updated (they stay uniform)."""
NO_WORKSPACE_LEARNING = 8
"""§10.5: the module weights are never updated (they stay 1/3 each)."""
NO_BOTTLENECK = 16
"""§10.6: the attentional limit is every valid tuple."""
NO_FEELING = 32
"""§10.7: every step runs in the good regime."""

FLAGS: dict[str, int] = {
    "full": 0,
    "no-stm": NO_STM,
    "no-ltm": NO_LTM,
    "no-memory": NO_STM | NO_LTM,
    "no-attention-learning": NO_ATTENTION_LEARNING,
    "no-workspace-learning": NO_WORKSPACE_LEARNING,
    "no-bottleneck": NO_BOTTLENECK,
    "no-feeling": NO_FEELING,
    # §10.8: with nothing learned and every valid tuple scored alike, the decision is uniform.
    "random-walk": (NO_STM | NO_LTM | NO_ATTENTION_LEARNING | NO_WORKSPACE_LEARNING
                    | NO_BOTTLENECK | NO_FEELING),
}
VARIANTS: tuple[str, ...] = tuple(FLAGS)
"""Every variant's name, the full model first (docs/model.md §10)."""
ABLATIONS: tuple[str, ...] = VARIANTS[1:]
"""The variants that switch something off."""


def variant_flags(name: str) -> int:
    """The mask of a variant's name; an unknown name is a ValueError with a suggestion."""
    if name not in FLAGS:
        raise ConfigError(f"unknown variant {name!r}{did_you_mean(str(name), VARIANTS)}; "
                         f"the variants are {', '.join(VARIANTS)}")
    return FLAGS[name]

VARIANT_SUMMARY: dict[str, str] = {
    "full": "the model of docs/model.md §4, nothing switched off",
    "no-stm": "§10.1: nothing enters the short-term memory; its lookups return 0",
    "no-ltm": "§10.2: nothing enters the long-term memory; its lookups return 0",
    "no-memory": "§10.3: no-stm and no-ltm together",
    "no-attention-learning": "§10.4: the attention weights stay uniform",
    "no-workspace-learning": "§10.5: the module weights stay at 1/3 each",
    "no-bottleneck": "§10.6: the attentional limit is every valid tuple",
    "no-feeling": "§10.7: every step runs in the good regime (no risk or critical reshaping, "
                  "no critical top-A, no near-death learning rate)",
    "random-walk": "§10.8: all of the above: a uniformly random valid move and magnitude each "
                   "step, nothing learned",
}
"""What each variant switches off, in one line (the exact rules are docs/model.md §10)."""
