"""The one parser of natural-language capability strings, and the default capabilities.

A robot's capabilities are NL text ("can navigate; cannot lift pallets"). The simulator decides
from it whether a robot may lift, the agent whether it may offer help, the LLM prompts quote
it. They must all read it the same way, so there is exactly one parser, tested on a truth table
of phrasings (negations such as "unable to", "cannot", "can't", "not able to").
"""

from __future__ import annotations

import re

#: Closed capability vocabulary: ability key -> the phrase used in requests and offers.
CAPABILITY_PHRASES: dict[str, str] = {
    "lift": "lift pallets",
    "navigate": "navigate",
    "push": "push objects",
    "carry": "carry loads",
}

#: Words that name an ability inside a clause (matched at a word start).
ABILITY_WORDS: dict[str, tuple[str, ...]] = {
    "lift": ("lift", "forklift", "raise", "pick up", "hoist"),
    "navigate": ("navigate", "drive", "move", "travel"),
    "push": ("push",),
    "carry": ("carry", "transport"),
}

#: A clause containing one of these denies every ability it names.
NEGATIONS: tuple[str, ...] = (
    "cannot", "can't", "cant", "can not", "unable", "not able", "incapable", "no ", "not ",
    "without", "never", "don't", "do not", "doesn't", "does not", "won't", "isn't",
)

#: NL capabilities of each robot type when a fleet file does not give them.
DEFAULT_CAPABILITIES: dict[str, str] = {
    "forklift": "can navigate; can lift pallets",
    "mobile_picker": "can navigate; cannot lift pallets",
}
GENERIC_CAPABILITIES = "can navigate; cannot lift pallets"

_CLAUSE_SPLIT = re.compile(r"[;,.]|\band\b|\bbut\b|\bwhile\b")


def _normalise(text: str) -> str:
    return " ".join(str(text).lower().replace("\u2019", "'").split())


def parse_capabilities(text: str) -> dict[str, bool]:
    """Abilities an NL capability string states, e.g. ``{"navigate": True, "lift": False}``.

    Clauses are split at ``;``, ``,``, ``.``, "and", "but", "while"; a clause with a negation
    word denies every ability it names. Abilities not mentioned are absent (unknown), and a
    later clause overrides an earlier one about the same ability.
    """
    result: dict[str, bool] = {}
    for clause in _CLAUSE_SPLIT.split(_normalise(text)):
        clause = clause.strip()
        if not clause:
            continue
        padded = f" {clause} "
        negated = any(f" {n}" in padded or padded.startswith(n) for n in NEGATIONS)
        for ability, words in ABILITY_WORDS.items():
            if any(re.search(rf"\b{re.escape(w)}", clause) for w in words):
                result[ability] = not negated
    return result


def has_ability(text: str, ability: str) -> bool:
    """True only when ``text`` states ``ability`` without negating it."""
    return parse_capabilities(text).get(ability, False)


def can_lift(text: str) -> bool:
    """Whether a robot with these capabilities may lift pallets (unknown means no)."""
    return has_ability(text, "lift")


def ability_of(phrase: str) -> str | None:
    """Ability key of a capability phrase ('lift pallets' -> 'lift')."""
    found = parse_capabilities(phrase)
    return next(iter(found), None)


def default_capabilities(robot_type: str) -> str:
    """NL capabilities of a robot type (forklifts lift pallets, mobile pickers do not)."""
    return DEFAULT_CAPABILITIES.get(str(robot_type), GENERIC_CAPABILITIES)
