"""Natural language -> temporal logic translation with a (base) language model.

This is the one code path both the NL->LTL benchmark and the help protocol's offer->STL step use:

* ``build_prompt``: a few-shot, completion-style prompt (the default model is a base model, so no
  chat template): ``Natural language: ...\\nLTL: ...\\n\\n`` per example, optionally with the
  grammar text in the prompt ("F+P") and, as in the paper's prompts, each example's and the
  query's propositions (``Propositions: a, b``) and the grammar rule naming them. The prompt is a
  FIXED prefix (instruction, grammar, examples) plus a short per-query suffix, so llama.cpp
  reuses the KV cache of the prefix from one query to the next;
* ``translate``: optionally decodes under the stl_planner GBNF ("F+C"), which makes every answer
  parse; the answer is parsed with the stl_planner parser either way;
* ``translate_lifted``: replaces each proposition phrase by a placeholder ``prop_i`` before the
  model sees the sentence and restores the names afterwards, so the model only has to get the
  temporal/logical structure right.

The grammar text and the parser are never defined here (one source of truth: stl_planner).
"""

from __future__ import annotations

import re
import time
from collections.abc import Callable, Collection, Sequence
from dataclasses import dataclass
from typing import Any

from help_agent.llm import LanguageModel, LanguageModelError

DEFAULT_INSTRUCTION = (
    "Translate each natural-language instruction into a linear temporal logic (LTL) formula. "
    "Operators: F(x) eventually, G(x) always, x U y until, ~x not, x & y and, x | y or, "
    "x -> y implies."
)
PLACEHOLDER = "prop_{}"
_WRAPPED_ROOT = "nl2tl-answer"


@dataclass(frozen=True)
class Translation:
    """One translation attempt; ``valid`` means the answer parsed (with the allowed names)."""

    text: str
    formula: Any | None
    valid: bool
    error: str
    seconds: float
    raw: str = ""
    prompt_tokens: int = 0
    completion_tokens: int = 0
    constrained: bool = False
    lifted: bool = False
    #: the answer was cut by max_tokens and completed by ``complete_cut_answer``
    repaired: bool = False


Example = tuple[str, str] | tuple[str, str, Sequence[str]]


def build_prompt(
    query: str,
    examples: Sequence[Example],
    *,
    grammar_in_prompt: str | None = None,
    instruction: str = DEFAULT_INSTRUCTION,
    label: str = "LTL",
    query_props: Sequence[str] | None = None,
    props_rule: Callable[[Sequence[str]], str] | None = None,
) -> str:
    """Few-shot completion prompt ending in ``"<label>:"`` for the model to continue.

    The examples come before anything query-specific, so consecutive prompts that share
    examples share a token prefix and the model's KV cache is reused.

    With ``query_props`` every block (examples and query) lists its propositions on a
    ``Propositions:`` line; examples then must be ``(sentence, formula, props)`` triples. With
    ``props_rule`` too, each block also carries ``Grammar rule: <props_rule(props)>`` (the one
    grammar rule that names the block's propositions; the rest of the grammar sits in
    ``grammar_in_prompt``, in the shared prefix).
    """
    return prompt_prefix(
        examples, grammar_in_prompt=grammar_in_prompt, instruction=instruction, label=label,
        with_props=query_props is not None, props_rule=props_rule,
    ) + prompt_suffix(query, label=label, props=query_props, props_rule=props_rule)


def prompt_prefix(
    examples: Sequence[Example],
    *,
    grammar_in_prompt: str | None = None,
    instruction: str = DEFAULT_INSTRUCTION,
    label: str = "LTL",
    with_props: bool = False,
    props_rule: Callable[[Sequence[str]], str] | None = None,
) -> str:
    """The query-independent part of ``build_prompt`` (instruction, grammar, examples)."""
    parts = []
    if instruction:
        parts.append(instruction.strip() + "\n\n")
    if grammar_in_prompt:
        parts.append(
            "Every formula follows this grammar (GBNF):\n" + grammar_in_prompt.strip() + "\n\n"
        )
    for example in examples:
        sentence, formula = example[0], example[1]
        props = None
        if with_props:
            if len(example) < 3:
                raise ValueError("examples need their propositions: (sentence, formula, props)")
            props = example[2]  # type: ignore[misc]
        block = prompt_suffix(sentence, label=label, props=props, props_rule=props_rule)
        parts.append(f"{block} {formula.strip()}\n\n")
    return "".join(parts)


def prompt_suffix(
    query: str,
    *,
    label: str = "LTL",
    props: Sequence[str] | None = None,
    props_rule: Callable[[Sequence[str]], str] | None = None,
) -> str:
    """One query block: the sentence, optionally its propositions and their grammar rule."""
    lines = [f"Natural language: {_one_line(query)}"]
    if props is not None:
        lines.append("Propositions: " + ", ".join(props))
        if props_rule is not None:
            lines.append("Grammar rule: " + _one_line(props_rule(props)))
    lines.append(f"{label}:")
    return "\n".join(lines)


def _one_line(text: str) -> str:
    return " ".join(text.split())


def _rename_rule(gbnf: str, old: str, new: str) -> str:
    """Rename a GBNF rule (definition and references), leaving strings/classes/comments alone."""
    out: list[str] = []
    i = 0
    n = len(gbnf)
    while i < n:
        ch = gbnf[i]
        if ch in '"[':
            close = '"' if ch == '"' else "]"
            j = i + 1
            while j < n and gbnf[j] != close:
                j += 2 if gbnf[j] == "\\" else 1
            out.append(gbnf[i : j + 1])
            i = j + 1
        elif ch == "#":
            j = gbnf.find("\n", i)
            j = n if j < 0 else j
            out.append(gbnf[i:j])
            i = j
        elif ch.isalnum() or ch in "-_":
            j = i
            while j < n and (gbnf[j].isalnum() or gbnf[j] in "-_"):
                j += 1
            word = gbnf[i:j]
            out.append(new if word == old else word)
            i = j
        else:
            out.append(ch)
            i += 1
    return "".join(out)


def answer_gbnf(gbnf: str) -> str:
    """Wrap a formula grammar (root rule ``root``) into the grammar of one prompt answer.

    The answer may start with one space (after ``"LTL:"`` the natural next token is
    ``" F"``) and may end with newlines or end-of-text. The newlines matter: the examples end
    in a blank line, so after a finished formula a base model wants the ``"\\n\\n"`` token; a
    grammar without it leaves only "continue the formula", and greedy decoding then loops
    (``F(a) | F(b) | F(a) | ...``). ``"\\n"`` is the stop string, so it never reaches the answer.
    """
    if not re.search(r"(?m)^\s*root\s*::=", gbnf):
        raise ValueError("the formula grammar has no 'root' rule")
    body = _rename_rule(gbnf, "root", _WRAPPED_ROOT + "-formula")
    return f'root ::= " "? {_WRAPPED_ROOT}-formula "\\n"*\n{body.strip()}\n'


def _parse(text: str, regions: Collection[str] | None) -> tuple[Any | None, str]:
    from stl_planner import parser

    try:
        return parser.parse(text, regions=regions), ""
    except Exception as exc:  # STLSyntaxError / UnknownRegionError: the answer is just invalid
        return None, f"{type(exc).__name__}: {str(exc).splitlines()[0]}"


def translate(
    model: LanguageModel,
    query: str,
    examples: Sequence[Example],
    *,
    gbnf: str | None,
    grammar_in_prompt: str | None,
    regions: Collection[str] | None,
    instruction: str = DEFAULT_INSTRUCTION,
    max_tokens: int = 96,
    label: str = "LTL",
    query_props: Sequence[str] | None = None,
    props_rule: Callable[[Sequence[str]], str] | None = None,
) -> Translation:
    """Translate ``query``; with ``gbnf`` the decoding is constrained to that formula grammar.

    ``query_props``/``props_rule``: see ``build_prompt`` (propositions listed in the prompt).

    ``regions`` are the proposition names the answer may use (``None``: any identifier). The
    answer is always parsed with the stl_planner parser, so unconstrained answers are checked the
    same way. Model failures are reported in ``error`` rather than raised.
    """
    start = time.perf_counter()
    prompt = build_prompt(
        query,
        examples,
        grammar_in_prompt=grammar_in_prompt,
        instruction=instruction,
        label=label,
        query_props=query_props,
        props_rule=props_rule,
    )
    grammar = answer_gbnf(gbnf) if gbnf is not None else None
    try:
        generation = model.generate(prompt, grammar=grammar, max_tokens=max_tokens, stop=("\n",))
    except LanguageModelError as exc:
        return Translation(
            text="",
            formula=None,
            valid=False,
            error=f"LanguageModelError: {exc}",
            seconds=time.perf_counter() - start,
            constrained=gbnf is not None,
        )
    text = generation.text.strip()
    formula, error = _parse(text, regions) if text else (None, "empty answer")
    repaired = False
    if error and generation.completion_tokens >= max_tokens:
        error = f"answer cut at max_tokens={max_tokens}; {error}"
        if grammar is not None:
            fixed = complete_cut_answer(text, regions)
            if fixed is not None:
                text, (formula, _) = fixed, _parse(fixed, regions)
                repaired = True
    return Translation(
        text=text,
        formula=formula,
        valid=formula is not None,
        error=error,
        seconds=time.perf_counter() - start,
        raw=generation.text,
        prompt_tokens=generation.prompt_tokens,
        completion_tokens=generation.completion_tokens,
        constrained=generation.constrained,
        repaired=repaired,
    )


def complete_cut_answer(text: str, regions: Collection[str] | None) -> str | None:
    """Finish a constrained answer that ran out of tokens (a small model can loop, e.g.
    ``F(a) | F(a) | F(a) | ...``) so that constrained decoding always yields a formula.

    Tries the longest prefix first, closed by the missing ``)`` after finishing a cut-off
    name or adding an atom; the stl_planner parser decides what is valid. Returns ``None`` only
    without any candidate (no regions to fill an operand and no parseable prefix).
    """
    names = sorted(regions or ())
    for end in range(len(text), -1, -1):
        head = text[:end].rstrip()
        depth = head.count("(") - head.count(")")
        if depth < 0:
            continue
        partial = re.search(r"[a-z_][a-z0-9_]*$", head)
        fillers = [""]
        if partial:
            fillers += [n[len(partial.group()) :] for n in names if n.startswith(partial.group())]
        glue = "" if not head or head[-1] in "(~" else " "
        fillers += [glue + n for n in names]
        for filler in fillers:
            candidate = head + filler + ")" * depth
            if candidate and _parse(candidate, regions)[0] is not None:
                return candidate
    return None


def lift(sentence: str, phrases: Sequence[tuple[str, str]]) -> tuple[str, dict[str, str]]:
    """Replace each proposition phrase in ``sentence`` by a placeholder ``prop_i``.

    ``phrases`` pairs a phrase with the proposition name it stands for. Placeholders are
    numbered by first occurrence in the sentence (the only order known before translating);
    phrases naming the same proposition share a placeholder; longer phrases win over their
    substrings. Returns the lifted sentence and the placeholder -> name map.
    """
    target = {p.lower(): name for p, name in phrases if p.strip()}
    if not target:
        return sentence, {}
    ordered = sorted(target, key=len, reverse=True)
    pattern = re.compile(
        r"(?<!\w)(" + "|".join(re.escape(p) for p in ordered) + r")(?!\w)", re.IGNORECASE
    )
    placeholders: dict[str, str] = {}
    by_name: dict[str, str] = {}

    def substitute(match: re.Match[str]) -> str:
        name = target[match.group(1).lower()]
        if name not in by_name:
            by_name[name] = PLACEHOLDER.format(len(by_name) + 1)
            placeholders[by_name[name]] = name
        return by_name[name]

    return pattern.sub(substitute, sentence), placeholders


def rename_props(text: str, mapping: dict[str, str]) -> str:
    """Rename whole identifiers in a formula text (``prop_1`` never touches ``prop_10``)."""
    if not mapping:
        return text
    pattern = re.compile(
        r"(?<![A-Za-z0-9_])("
        + "|".join(re.escape(k) for k in sorted(mapping, key=len, reverse=True))
        + r")(?![A-Za-z0-9_])"
    )
    return pattern.sub(lambda m: mapping[m.group(1)], text)


def translate_lifted(
    model: LanguageModel,
    query: str,
    phrases: Sequence[tuple[str, str]],
    examples: Sequence[Example],
    *,
    grammar_for: Callable[[Sequence[str]], str] | None,
    grammar_in_prompt: str | None,
    regions: Collection[str] | None = None,
    instruction: str = DEFAULT_INSTRUCTION,
    max_tokens: int = 96,
    label: str = "LTL",
    list_props: bool = False,
    props_rule: Callable[[Sequence[str]], str] | None = None,
) -> Translation:
    """Lifted translation: placeholders in, names restored out.

    ``list_props``: list the query's placeholders in the prompt (examples must then be lifted
    ``(sentence, formula, placeholders)`` triples); ``props_rule`` as in ``build_prompt``.

    ``examples`` must already be lifted (see ``lift``). ``grammar_for(placeholders)`` builds the
    constraining grammar over the placeholders (``None``: unconstrained). The restored formula is
    parsed again against ``regions`` (default: the names in ``phrases``).
    """
    allowed = regions if regions is not None else sorted({name for _, name in phrases})
    lifted_query, placeholders = lift(query, phrases)
    names = list(placeholders)
    if not names:  # no phrase found: nothing to lift, translate the sentence as it is
        return translate(
            model,
            query,
            examples,
            gbnf=grammar_for(list(allowed)) if grammar_for is not None else None,
            grammar_in_prompt=grammar_in_prompt,
            regions=allowed,
            instruction=instruction,
            max_tokens=max_tokens,
            label=label,
            query_props=sorted(allowed) if list_props else None,
            props_rule=props_rule,
        )
    gbnf = grammar_for(names) if grammar_for is not None else None
    inner = translate(
        model,
        lifted_query,
        examples,
        gbnf=gbnf,
        grammar_in_prompt=grammar_in_prompt,
        regions=names or None,
        instruction=instruction,
        max_tokens=max_tokens,
        label=label,
        query_props=names if list_props else None,
        props_rule=props_rule,
    )
    text = rename_props(inner.text, placeholders)
    if inner.valid:
        formula, error = _parse(text, allowed)
    else:
        formula, error = None, inner.error
    return Translation(
        text=text,
        formula=formula,
        valid=formula is not None,
        error=error,
        seconds=inner.seconds,
        raw=inner.raw,
        prompt_tokens=inner.prompt_tokens,
        completion_tokens=inner.completion_tokens,
        constrained=inner.constrained,
        lifted=True,
        repaired=inner.repaired,
    )
