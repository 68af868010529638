"""Experiment 1: NL->LTL translation benchmark (the paper's Table I) on the navi dataset.

The paper's variants (Choe et al., Sec. IV-A): ``F`` few-shot prompting; ``+P`` the BNF grammar
in the prompt; ``+C`` grammar-constrained decoding. As in the paper's prompts, every variant lists
each example's and the query's propositions; ``+P`` also shows the grammar that ``+C`` enforces:
its fixed rules once in the prompt prefix, and per block the one rule naming the block's
propositions (so the prompt stays a fixed prefix plus a short per-query suffix and llama.cpp
reuses the prefix's KV cache).

Extensions (not in the paper, reported apart): ``+L`` lifted translation with ORACLE lifting (the
dataset's gold proposition spans are replaced by placeholders before the model); ``+R``
retrieved shots (the k most similar pool items) on a template-disjoint split (no evaluated item
shares its lifted sentence or lifted formula with the retrieval pool); and two no-LLM baselines on
the same items: ``NN-copy`` (copy the nearest pool item's lifted formula) and ``lookup`` (copy the
formula of an identical lifted sentence in the pool, else no answer).

Metrics per item: ``valid_syntactic`` (the paper's validity: parses under the LTL grammar with any
identifier), ``valid_grounded`` (and uses only the item's propositions), ``equivalent`` (the
paper's accuracy: LTL-equivalent to the ground truth, decided with lbt + an emptiness check,
``warehouse_experiments.exp1.ltl_equivalence``).

Runs are resumable: per-item rows are appended to ``<out>/items.csv`` as they are produced and a
rerun skips the rows already there; ``<out>/summary.md`` is rewritten atomically (Wilson 95 %
intervals per cell, exact McNemar tests between variants on shared items, the paper's cells
beside ours). ``summarize DIR`` regenerates the summary from the CSV alone.

Other modes: ``coverage`` (share of the ground truths the grammar accepts and the parser reads),
``crosscheck`` (the automaton equivalence checker against a lasso brute force).
"""

from __future__ import annotations

import argparse
import csv
import dataclasses
import functools
import itertools
import logging
import math
import os
import shlex
import statistics
import sys
import time
from collections import Counter, defaultdict
from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from help_agent.llm import LanguageModel, LanguageModelError, LlamaCppModel
from help_agent.nl2tl import Translation, lift, rename_props, translate, translate_lifted
from help_common.files import write_atomic
from warehouse_experiments.exp1 import ltl_equivalence as eq
from warehouse_experiments.exp1.dataset import (
    DatasetError,
    NaviItem,
    Split,
    lifted_pair,
    load_navi,
    protocol_split,
    template_disjoint_split,
)

LOGGER = logging.getLogger("warehouse_experiments.exp1.benchmark")
PAPER_VARIANTS = ("F", "F+P", "F+C", "F+P+C")
BASELINES = ("NN-copy", "lookup")
ALL_VARIANTS = (*PAPER_VARIANTS, "F+P+C+L", "F+P+C+L+R", *BASELINES)
SPLITS = ("random", "disjoint")
#: every rerun's shuffle reserves this many few-shot examples (a k-shot prompt uses the first k),
#: so cells run at different times with different --shots share their items and examples
SHOT_POOL = 20
#: seed offset of the template-disjoint split, so its draws differ from the random split's
DISJOINT_SEED = 1000
ITEMS_CSV = "items.csv"
SUMMARY_MD = "summary.md"
_FLAG_ORDER = "FPCLR"
#: lasso words |u| + |v| <= this per number of propositions (4 props: 12,816 words)
LASSO_LENGTH = {0: 8, 1: 8, 2: 6, 3: 4, 4: 3}


@dataclass(frozen=True)
class PaperCell:
    """One cell of the paper's appendix table (Table IV, 'Experiment I Full Results')."""

    model: str
    variant: str
    shots: int
    accuracy: str
    validity: str
    ms: str


#: copied cell by cell from the paper's appendix table ``tab:full_ablation`` (Table I is a subset
#: of it). The 5-shot GPT-4 row is labelled "GPT-4 prompt, no constraint" in the appendix and
#: "GPT-4 F + P" in Table I; "F (baseline)" is the NL2TL GPT-4 result (Chen et al. 2023).
PAPER = (
    PaperCell("Gemma 3 27B", "F+P+C", 5, "56.80 ± 8.76", "100.0 ± 0.0", "801.6 ± 36.2"),
    PaperCell("Gemma 3 27B", "F+P", 5, "63.00 ± 5.87", "99.8 ± 0.45", "583.4 ± 28.2"),
    PaperCell("Gemma 3 27B", "F", 5, "56.80 ± 4.76", "99.0 ± 1.22", "410.2 ± 9.2"),
    PaperCell("Gemma 3 27B", "F+C", 5, "49.40 ± 5.59", "100.0 ± 0.0", "629.4 ± 26.1"),
    PaperCell("GPT-4", "F+P", 5, "64.10 ± 8.79", "100.0 ± 0.0", "803.7 ± 30.3"),
    PaperCell("Gemma 3 27B", "F+P+C", 20, "76.73 ± 2.93", "100.0 ± 0.0", "1191.7 ± 14.1"),
    PaperCell("Gemma 3 27B", "F+P", 20, "89.73 ± 2.37", "100.0 ± 0.0", "974.9 ± 2.5"),
    PaperCell("Gemma 3 27B", "F", 20, "86.00 ± 0.40", "100.0 ± 0.0", "414.9 ± 3.9"),
    PaperCell("Gemma 3 27B", "F+C", 20, "72.27 ± 2.89", "100.0 ± 0.0", "633.5 ± 8.5"),
    PaperCell("GPT-4", "F+P", 20, "92.73 ± 3.00", "100.0 ± 0.0", "2736.9 ± 25.2"),
    PaperCell("GPT-4 (NL2TL)", "F (baseline)", 20, "87", "--", "--"),
)
OUR_MODEL = "Gemma 3 270M"


# ------------------------------------------------------------------------------------ variants


@dataclass(frozen=True)
class Variant:
    """One method variant; the name is its flags joined by '+' in the order F, P, C, L, R,
    or one of the no-LLM baselines (``NN-copy``, ``lookup``)."""

    prompt_grammar: bool
    constrained: bool
    lifted: bool
    retrieved: bool
    baseline: str = ""

    @property
    def name(self) -> str:
        if self.baseline:
            return self.baseline
        flags = ["F"]
        flags += ["P"] if self.prompt_grammar else []
        flags += ["C"] if self.constrained else []
        flags += ["L"] if self.lifted else []
        flags += ["R"] if self.retrieved else []
        return "+".join(flags)

    @property
    def uses_model(self) -> bool:
        return not self.baseline

    @staticmethod
    def parse(text: str) -> Variant:
        for baseline in BASELINES:
            if text.strip().lower() == baseline.lower():
                return Variant(False, False, True, True, baseline)
        flags = [f.strip().upper() for f in text.split("+") if f.strip()]
        unknown = [f for f in flags if len(f) != 1 or f not in _FLAG_ORDER]
        if not flags or flags[0] != "F" or unknown or len(set(flags)) != len(flags):
            raise ValueError(
                f"bad variant {text!r}: use F followed by any of +P (grammar in prompt), "
                "+C (constrained decoding), +L (lifted), +R (retrieved shots), e.g. F+P+C, "
                f"or a no-LLM baseline ({', '.join(BASELINES)})"
            )
        return Variant("P" in flags, "C" in flags, "L" in flags, "R" in flags)


# ------------------------------------------------------------------------------------- grammar


def _grammar_module() -> Any:
    from stl_planner import grammar

    return grammar


@functools.lru_cache(maxsize=4096)
def ltl_gbnf(props: tuple[str, ...] | None) -> str:
    """The stl_planner grammar cut down to plain LTL over ``props`` (None: any identifier)."""
    return _grammar_module().gbnf(
        regions=list(props) if props is not None else None,
        intervals=False,
        allow_at=False,
        allow_pnp=False,
        allow_constants=False,
    )


_REGION_RULE = "region ::="


def props_rule(props: Sequence[str]) -> str:
    """The one rule of ``ltl_gbnf(props)`` that names the propositions (``region ::= ...``)."""
    (line,) = [x for x in ltl_gbnf(tuple(props)).splitlines() if x.startswith(_REGION_RULE)]
    return line


@functools.lru_cache(maxsize=1)
def prompt_grammar() -> str:
    """The grammar text of ``+P``: every rule of the constraining grammar but the proposition
    rule, which each prompt block gives for its own propositions (``props_rule``). Fixed
    rules + a block's rule = exactly the grammar ``+C`` enforces for that block."""
    lines = ltl_gbnf(("p",)).splitlines()
    kept = [x for x in lines if not x.startswith(_REGION_RULE)]
    if len(kept) != len(lines) - 1:
        raise RuntimeError("the stl_planner grammar no longer has one 'region' rule")
    kept = [x for x in kept if not x.startswith("#")]  # the generator's header comment
    kept.append("# region ::= the propositions of the instruction (its 'Grammar rule' line)")
    return "\n".join(kept)


@functools.lru_cache(maxsize=8192)
def ground_truth(item: NaviItem) -> Any:
    from stl_planner import parser

    return parser.parse(item.ltl, regions=list(item.props))


def prompt_props(item: NaviItem) -> list[str]:
    """The propositions a prompt lists for an item: sorted (their order must not leak the
    formula's order)."""
    return sorted(item.props)


def example_pair(item: NaviItem, lifted: bool) -> tuple[str, str, list[str]]:
    """A few-shot example (sentence, formula printed canonically by the parser, propositions)."""
    text = str(ground_truth(item))
    if lifted:
        sentence, formula = lifted_pair(item, text)
        return sentence, formula, list(lift(item.sentence, item.phrases)[1])
    return item.sentence, text, prompt_props(item)


# ----------------------------------------------------------------------------------- retrieval


def _features(lifted_sentence: str) -> frozenset[str]:
    words = ["prop" if w.startswith("prop_") else w for w in lifted_sentence.lower().split()]
    return frozenset(words) | frozenset(f"{a} {b}" for a, b in zip(words, words[1:], strict=False))


class Retriever:
    """Nearest pool items by Jaccard similarity of lifted-sentence unigrams and bigrams.

    The proposition words are lifted away first, so similarity reflects the temporal phrasing
    ("repeatedly", "never", "until"), which is what decides the formula's structure.
    """

    def __init__(self, pool: Sequence[NaviItem]) -> None:
        self.pool = list(pool)
        self._lifted = [lifted_pair(item) for item in self.pool]
        self._features = [_features(s) for s, _ in self._lifted]
        self._by_sentence: dict[str, Counter] = defaultdict(Counter)
        for sentence, formula in self._lifted:
            self._by_sentence[sentence][formula] += 1

    def nearest(self, query_lifted: str, k: int) -> list[NaviItem]:
        """The k most similar pool items, least similar first (the best sits next to the query)."""
        query = _features(query_lifted)
        scored = []
        for i, feats in enumerate(self._features):
            union = len(query | feats)
            scored.append((len(query & feats) / union if union else 0.0, -i))
        best = sorted(scored, reverse=True)[:k]
        return [self.pool[-neg_i] for _, neg_i in reversed(best)]

    def lookup(self, query_lifted: str) -> str | None:
        """The most frequent lifted formula of pool items with exactly this lifted sentence."""
        formulas = self._by_sentence.get(query_lifted)
        return formulas.most_common(1)[0][0] if formulas else None


# ------------------------------------------------------------------------------- output checks


@dataclass(frozen=True)
class Checked:
    """An output judged against an item."""

    valid_syntactic: bool
    valid_grounded: bool
    equivalent: bool
    error: str


def _has_constant(ltl: eq.Ltl) -> bool:
    if ltl[0] in ("t", "f"):
        return True
    return any(isinstance(c, tuple) and _has_constant(c) for c in ltl[1:])


def check_output(text: str, item: NaviItem) -> Checked:
    """Syntactic validity (the paper's: parses under the LTL grammar, any identifier), grounded
    validity (and only the item's propositions) and equivalence to the ground truth.

    The LTL grammar has no constants, intervals, ``at(..)`` or ``pnp(..)``: an answer the STL
    parser reads but that uses them is not syntactically valid LTL. Equivalence is decided for
    every syntactically valid answer; a checker failure counts as not equivalent.
    """
    from stl_planner import parser

    if not text.strip():
        return Checked(False, False, False, "empty answer")
    try:
        ltl = eq.to_ltl(parser.parse(text, regions=None))
    except Exception as exc:  # STLSyntaxError / LtlEquivalenceError: not valid LTL
        return Checked(False, False, False, f"{type(exc).__name__}: {str(exc).splitlines()[0]}")
    if _has_constant(ltl):
        return Checked(False, False, False, "constant true/false is not in the LTL grammar")
    unknown = sorted(set(eq.props_of(ltl)) - set(item.props))
    grounded = not unknown
    error = f"names outside the item's propositions: {', '.join(unknown)}" if unknown else ""
    try:
        equivalent = eq.equivalent(ltl, ground_truth(item))
    except eq.LtlEquivalenceError as exc:
        return Checked(True, grounded, False, f"equivalence check failed: {exc}")
    return Checked(True, grounded, equivalent, error)


# ------------------------------------------------------------------------------------- results


@dataclass
class Row:
    """One evaluated item of one (split, variant, shots, rerun) cell: a row of ``items.csv``."""

    item_id: int
    variant: str
    shots: int
    rerun: int
    output: str
    valid_syntactic: bool
    valid_grounded: bool
    equivalent: bool
    seconds: float
    split: str = "random"
    ground_truth: str = ""
    error: str = ""
    prompt_tokens: int = 0
    completion_tokens: int = 0
    repaired: bool = False

    @property
    def key(self) -> tuple[str, str, int, int, int]:
        return (self.split, self.variant, self.shots, self.rerun, self.item_id)


FIELDS = [f.name for f in dataclasses.fields(Row)]


def _convert(kind: Any, raw: str) -> Any:
    if kind in ("bool", bool):
        return raw == "True"
    if kind in ("int", int):
        return int(raw or 0)
    if kind in ("float", float):
        return float(raw or 0.0)
    return raw


def read_rows(path: str | Path) -> list[Row]:
    """Rows of a per-item CSV; a last line cut by an interrupted write is ignored."""
    file = Path(path)
    if not file.is_file():
        return []
    text = file.read_text(encoding="utf-8")
    if text and not text.endswith("\n"):
        text = text[: text.rfind("\n") + 1]
    types = {f.name: f.type for f in dataclasses.fields(Row)}
    rows = []
    for record in csv.DictReader(text.splitlines()):
        if None in record.values() or record.get("item_id") in (None, ""):
            continue
        rows.append(Row(**{name: _convert(kind, record.get(name) or "")
                           for name, kind in types.items()}))
    return rows


class ResultStore:
    """Append-only per-item CSV: loads what is done, appends and flushes each new row."""

    def __init__(self, path: str | Path) -> None:
        self.path = Path(path)
        self.rows = read_rows(self.path)
        self.done = {r.key for r in self.rows}
        self.path.parent.mkdir(parents=True, exist_ok=True)
        if self.path.is_file():
            text = self.path.read_text(encoding="utf-8")
            if text and not text.endswith("\n"):  # drop a line cut by an interrupted write
                self.path.write_text(text[: text.rfind("\n") + 1], encoding="utf-8")
        fresh = not self.path.is_file() or self.path.stat().st_size == 0
        self._handle = self.path.open("a", newline="", encoding="utf-8")
        self._writer = csv.DictWriter(self._handle, fieldnames=FIELDS)
        if fresh:
            self._writer.writeheader()
            self._handle.flush()

    def append(self, row: Row) -> None:
        if row.key in self.done:
            raise ValueError(f"row {row.key} is already stored")
        self._writer.writerow({f: getattr(row, f) for f in FIELDS})
        self._handle.flush()
        os.fsync(self._handle.fileno())
        self.rows.append(row)
        self.done.add(row.key)

    def close(self) -> None:
        self._handle.close()


# ------------------------------------------------------------------------------------- running


def translate_item(
    model: LanguageModel,
    item: NaviItem,
    variant: Variant,
    examples: Sequence[NaviItem],
    *,
    max_tokens: int,
) -> Translation:
    """Run one LLM variant on one item through the shared nl2tl code path.

    Every variant lists the propositions (placeholders when lifted); ``+P`` adds the grammar's
    fixed rules to the prompt prefix and each block's proposition rule; ``+C`` decodes under
    the same grammar over the item's propositions.
    """
    grammar_text = prompt_grammar() if variant.prompt_grammar else None
    rule = props_rule if variant.prompt_grammar else None
    if variant.lifted:
        return translate_lifted(
            model,
            item.sentence,
            item.phrases,
            [example_pair(e, lifted=True) for e in examples],
            grammar_for=(lambda names: ltl_gbnf(tuple(names))) if variant.constrained else None,
            grammar_in_prompt=grammar_text,
            regions=list(item.props),
            max_tokens=max_tokens,
            list_props=True,
            props_rule=rule,
        )
    props = prompt_props(item)
    return translate(
        model,
        item.sentence,
        [example_pair(e, lifted=False) for e in examples],
        gbnf=ltl_gbnf(tuple(props)) if variant.constrained else None,
        grammar_in_prompt=grammar_text,
        regions=props if variant.constrained else None,
        max_tokens=max_tokens,
        query_props=props,
        props_rule=rule,
    )


def baseline_output(retriever: Retriever, item: NaviItem, kind: str) -> str:
    """No-LLM answers: the nearest pool item's lifted formula (``NN-copy``) or the formula of an
    identical lifted sentence (``lookup``, empty when there is none), names restored."""
    query, placeholders = lift(item.sentence, item.phrases)
    if kind == "NN-copy":
        (nearest,) = retriever.nearest(query, 1)
        formula = lifted_pair(nearest, str(ground_truth(nearest)))[1]
    elif kind == "lookup":
        formula = retriever.lookup(query) or ""
    else:
        raise ValueError(f"unknown baseline {kind!r}")
    return rename_props(formula, placeholders)


@dataclass(frozen=True)
class Cell:
    """One planned (split, shots, rerun, variant) cell of a run."""

    split: str
    shots: int
    rerun: int
    variant: Variant


def plan(
    split: str, variants: Sequence[Variant], shots: Sequence[int], reruns: int
) -> list[Cell]:
    """Cells in run order: shot counts in the order given, then reruns, then variants (so the
    shot count asked first is complete for every variant and rerun before the next starts).
    Baselines take no shots: they appear once per rerun, with shots = 0."""
    cells = []
    for k in shots:
        for rerun in range(reruns):
            for variant in variants:
                if variant.uses_model:
                    cells.append(Cell(split, k, rerun, variant))
    for rerun in range(reruns):
        for variant in variants:
            if not variant.uses_model:
                cells.append(Cell(split, 0, rerun, variant))
    return cells


def draw(items: Sequence[NaviItem], split: str, n: int, rerun: int, seed: int) -> Split:
    """The items (and shots, pool) of one rerun of a split; stable under growing ``n``."""
    if split == "random":
        return protocol_split(items, n, SHOT_POOL, seed + rerun)
    if split == "disjoint":
        return template_disjoint_split(items, n, seed + DISJOINT_SEED + rerun)
    raise ValueError(f"unknown split {split!r} (use {', '.join(SPLITS)})")


def run_cells(
    items: Sequence[NaviItem],
    cells: Sequence[Cell],
    n: int,
    store: ResultStore,
    *,
    model_factory: Any = None,
    seed: int = 0,
    max_tokens: int = 64,
    progress: bool = True,
    on_progress: Any = None,
) -> int:
    """Evaluate every (cell, item) not yet in ``store``; returns how many rows were added.

    ``model_factory()`` is called once, only if some LLM cell still has work. ``on_progress()``
    is called after each finished cell and every 25 rows (to rewrite the summary).
    """
    from tqdm import tqdm

    splits: dict[tuple[str, int], Split] = {}
    retrievers: dict[tuple[str, int], Retriever] = {}
    work = []
    for cell in cells:
        key = (cell.split, cell.rerun)
        if key not in splits:
            splits[key] = draw(items, cell.split, n, cell.rerun, seed)
        todo = [
            item
            for item in splits[key].evaluated
            if (cell.split, cell.variant.name, cell.shots, cell.rerun, item.row) not in store.done
        ]
        if todo:
            work.append((cell, todo))
    total = sum(len(todo) for _, todo in work)
    if not total:
        return 0
    model = None
    if any(cell.variant.uses_model for cell, _ in work):
        model = model_factory()
    bar = tqdm(total=total, unit="item", disable=not progress, dynamic_ncols=True)
    added = 0
    for cell, todo in work:
        split = splits[(cell.split, cell.rerun)]
        needs_retriever = cell.variant.retrieved or not cell.variant.uses_model
        if needs_retriever and (cell.split, cell.rerun) not in retrievers:
            retrievers[(cell.split, cell.rerun)] = Retriever(split.pool)
        retriever = retrievers.get((cell.split, cell.rerun))
        bar.set_description(
            f"{cell.split} r{cell.rerun} {cell.variant.name} {cell.shots}-shot"
        )
        for item in todo:
            tokens = (0, 0)
            repaired = False
            if not cell.variant.uses_model:
                start = time.perf_counter()
                output = baseline_output(retriever, item, cell.variant.baseline)
                seconds = time.perf_counter() - start
            else:
                if cell.variant.retrieved:
                    examples = retriever.nearest(lift(item.sentence, item.phrases)[0], cell.shots)
                else:
                    examples = split.shots[: cell.shots]
                translation = translate_item(
                    model, item, cell.variant, examples, max_tokens=max_tokens
                )
                output, seconds = translation.text, translation.seconds
                tokens = (translation.prompt_tokens, translation.completion_tokens)
                repaired = translation.repaired
            checked = check_output(output, item)
            store.append(
                Row(
                    item_id=item.row,
                    variant=cell.variant.name,
                    shots=cell.shots,
                    rerun=cell.rerun,
                    output=output,
                    valid_syntactic=checked.valid_syntactic,
                    valid_grounded=checked.valid_grounded,
                    equivalent=checked.equivalent,
                    seconds=round(seconds, 4),
                    split=cell.split,
                    ground_truth=item.ltl,
                    error=checked.error,
                    prompt_tokens=tokens[0],
                    completion_tokens=tokens[1],
                    repaired=repaired,
                )
            )
            added += 1
            bar.update(1)
            if on_progress is not None and added % 25 == 0:
                on_progress()
        if on_progress is not None:
            on_progress()
    bar.close()
    return added


# ---------------------------------------------------------------------------------- statistics

Z95 = 1.959963984540054


def wilson(successes: int, trials: int, z: float = Z95) -> tuple[float, float]:
    """Wilson score interval (as fractions) for ``successes`` out of ``trials``."""
    if trials <= 0:
        return (0.0, 1.0)
    if not 0 <= successes <= trials:
        raise ValueError("need 0 <= successes <= trials")
    p = successes / trials
    denom = 1.0 + z * z / trials
    centre = (p + z * z / (2 * trials)) / denom
    half = z * math.sqrt(p * (1 - p) / trials + z * z / (4 * trials * trials)) / denom
    lo = 0.0 if successes == 0 else max(0.0, centre - half)
    hi = 1.0 if successes == trials else min(1.0, centre + half)
    return (lo, hi)


def mcnemar_exact(b: int, c: int) -> float:
    """Two-sided exact McNemar p-value from the discordant counts ``b`` and ``c``."""
    n = b + c
    if n == 0:
        return 1.0
    tail = sum(math.comb(n, i) for i in range(min(b, c) + 1)) / 2.0**n
    return min(1.0, 2.0 * tail)


# ------------------------------------------------------------------------------------- summary


@dataclass(frozen=True)
class Summary:
    """One (split, variant, shots) cell over its reruns."""

    split: str
    variant: str
    shots: int
    per_rerun: tuple[tuple[int, int], ...]  # (rerun, items)
    accuracy_runs: tuple[float, ...]  # % per rerun
    equivalent: int
    syntactic: int
    grounded: int
    items: int
    ms: float
    repaired: int

    def rate(self, count: int) -> tuple[float, float, float]:
        lo, hi = wilson(count, self.items)
        return 100.0 * count / self.items, 100.0 * lo, 100.0 * hi


def _variant_order(name: str) -> int:
    return ALL_VARIANTS.index(name) if name in ALL_VARIANTS else len(ALL_VARIANTS)


def summarize(rows: Iterable[Row]) -> list[Summary]:
    cells: dict[tuple[str, str, int], dict[int, list[Row]]] = defaultdict(lambda: defaultdict(list))
    for r in rows:
        cells[(r.split, r.variant, r.shots)][r.rerun].append(r)
    out = []
    for (split, variant, shots), runs in sorted(
        cells.items(),
        key=lambda kv: (SPLITS.index(kv[0][0]) if kv[0][0] in SPLITS else 9, -kv[0][2],
                        _variant_order(kv[0][1]), kv[0][1]),
    ):
        flat = [r for rerun in sorted(runs) for r in runs[rerun]]
        out.append(
            Summary(
                split=split,
                variant=variant,
                shots=shots,
                per_rerun=tuple((rerun, len(runs[rerun])) for rerun in sorted(runs)),
                accuracy_runs=tuple(
                    100.0 * sum(r.equivalent for r in runs[k]) / len(runs[k]) for k in sorted(runs)
                ),
                equivalent=sum(r.equivalent for r in flat),
                syntactic=sum(r.valid_syntactic for r in flat),
                grounded=sum(r.valid_grounded for r in flat),
                items=len(flat),
                ms=1000.0 * statistics.fmean(r.seconds for r in flat),
                repaired=sum(r.repaired for r in flat),
            )
        )
    return out


@dataclass(frozen=True)
class Paired:
    """Exact McNemar test of two variants on the items both were run on (same rerun)."""

    split: str
    shots: int
    a: str
    b: str
    shared: int
    a_only: int
    b_only: int
    p: float


def paired_tests(
    rows: Iterable[Row], pairs: Sequence[tuple[str, str]] | None = None
) -> list[Paired]:
    """McNemar tests between variants of the same split and shot count, on shared items."""
    outcome: dict[tuple[str, int, str], dict[tuple[int, int], bool]] = defaultdict(dict)
    for r in rows:
        outcome[(r.split, r.shots, r.variant)][(r.rerun, r.item_id)] = r.equivalent
    groups: dict[tuple[str, int], list[str]] = defaultdict(list)
    for split, shots, variant in outcome:
        groups[(split, shots)].append(variant)
    # the no-LLM baselines (shots 0) are paired with the LLM variants of every shot count
    shots_of = {(split, shots, v): shots for split, shots, v in outcome}
    for (split, shots), variants in list(groups.items()):
        if shots:
            for v in groups.get((split, 0), []):
                variants.append(v)
                shots_of[(split, shots, v)] = 0
    tests = []
    for (split, shots), variants in sorted(groups.items(), key=lambda kv: (kv[0][0], -kv[0][1])):
        variants = sorted(variants, key=lambda v: (_variant_order(v), v))
        candidates = pairs if pairs is not None else list(itertools.combinations(variants, 2))
        for a, b in candidates:
            if a not in variants or b not in variants:
                continue
            if shots and shots_of[(split, shots, a)] == shots_of[(split, shots, b)] == 0:
                continue  # two baselines: tested once, in their own (shots 0) group
            ra = outcome[(split, shots_of[(split, shots, a)], a)]
            rb = outcome[(split, shots_of[(split, shots, b)], b)]
            shared = sorted(set(ra) & set(rb))
            if not shared:
                continue
            a_only = sum(ra[k] and not rb[k] for k in shared)
            b_only = sum(rb[k] and not ra[k] for k in shared)
            tests.append(Paired(split, shots, a, b, len(shared), a_only, b_only,
                                mcnemar_exact(a_only, b_only)))
    return tests


def _pct(value: tuple[float, float, float]) -> str:
    return f"{value[0]:.1f} [{value[1]:.1f}–{value[2]:.1f}]"


def _accuracy(s: Summary) -> str:
    if len(s.accuracy_runs) > 1:
        sd = statistics.stdev(s.accuracy_runs)
        return f"{statistics.fmean(s.accuracy_runs):.1f} ± {sd:.1f} ({_pct(s.rate(s.equivalent))})"
    return _pct(s.rate(s.equivalent))


def _reach(s: Summary) -> str:
    sizes = {n for _, n in s.per_rerun}
    if len(sizes) == 1:
        return f"{sizes.pop()} × {len(s.per_rerun)}"
    return "+".join(str(n) for _, n in s.per_rerun)


EXTENSION_LABELS = {
    "F+P+C+L": "F+P+C+L (oracle lifting)",
    "F+P+C+L+R": "F+P+C+L+R (oracle lifting, retrieved shots)",
    "NN-copy": "NN-copy (no LLM: nearest pool item's formula)",
    "lookup": "lookup (no LLM: identical lifted sentence in the pool)",
}


def markdown_summary(rows: Sequence[Row], *, source: str = ITEMS_CSV) -> str:
    """The paper's table beside ours, the extension rows apart, and the paired tests."""
    summaries = summarize(rows)
    ours = {(s.variant, s.shots): s for s in summaries if s.split == "random"
            and s.variant in PAPER_VARIANTS}
    lines = [
        "# Experiment 1 — NL→LTL on the navi set: the paper's table beside ours",
        "",
        f"Generated by `scripts/bench_nl2ltl summarize` from `{source}` ({len(rows)} per-item "
        "rows); do not edit by hand.",
        "",
        "Accuracy: mean ± sd over reruns (the paper's form), then the pooled share over all of "
        "the cell's items with its Wilson 95 % interval in brackets. Validity (syntactic) = the "
        "paper's metric: parses under the LTL grammar with any identifier. Validity (grounded) "
        "= also uses only the item's propositions. n × reruns = items per rerun × reruns "
        "(uneven reruns listed one by one). Paper: Choe et al., appendix table 'Experiment I "
        "Full Results' (mean ± sd over 3 reruns of 500 items); their model is Gemma 3 27B, ours "
        f"is {OUR_MODEL} (base, Q4_K_M GGUF, llama.cpp, 1 CPU thread).",
        "",
        "## Paper protocol (random split; F, F+P, F+C, F+P+C)",
        "",
        "| Shots | Variant | Paper model | Paper accuracy % | Paper validity % | Paper ms | "
        "Our model | Our accuracy % | Our validity % (syntactic) | Our validity % (grounded) "
        "| Our ms | n × reruns |",
        "| ---: | --- | --- | ---: | ---: | ---: | --- | ---: | ---: | ---: | ---: | ---: |",
    ]
    for cell in sorted(PAPER, key=lambda c: -c.shots):
        s = ours.get((cell.variant, cell.shots)) if cell.model == "Gemma 3 27B" else None
        if s is None:
            mine = "| — | not run | — | — | — | — |" if cell.model == "Gemma 3 27B" else (
                "| — | — | — | — | — | — |")
        else:
            mine = (f"| {OUR_MODEL} | {_accuracy(s)} | {_pct(s.rate(s.syntactic))} | "
                    f"{_pct(s.rate(s.grounded))} | {s.ms:.0f} | {_reach(s)} |")
        lines.append(f"| {cell.shots} | {cell.variant} | {cell.model} | {cell.accuracy} | "
                     f"{cell.validity} | {cell.ms} {mine}")
    extension = [s for s in summaries if (s.split, s.variant) not in
                 {("random", v) for v in PAPER_VARIANTS}]
    lines += [
        "",
        "## Extensions (not in the paper)",
        "",
        "L = ORACLE lifting: the dataset's gold proposition spans are replaced by placeholders "
        "before the model sees the sentence (a deployed system would have to predict them). "
        "R = the k most similar pool items as shots. Split `disjoint` = template-disjoint: no "
        "evaluated item shares its lifted sentence or its lifted formula with the retrieval "
        "pool; split `random` = the paper's draw (pool = every non-evaluated item). The no-LLM "
        "baselines run on the same items as the LLM rows of their split.",
        "",
        "| Split | Variant | Shots | Accuracy % | Validity % (syntactic) | "
        "Validity % (grounded) | ms | n × reruns |",
        "| --- | --- | ---: | ---: | ---: | ---: | ---: | ---: |",
    ]
    for s in extension:
        label = EXTENSION_LABELS.get(s.variant, s.variant)
        shots = "—" if s.shots == 0 else str(s.shots)
        lines.append(f"| {s.split} | {label} | {shots} | {_accuracy(s)} | "
                     f"{_pct(s.rate(s.syntactic))} | {_pct(s.rate(s.grounded))} | {s.ms:.1f} | "
                     f"{_reach(s)} |")
    if not extension:
        lines.append("| — | not run | | | | | | |")
    tests = paired_tests(rows)
    lines += [
        "",
        "## Paired tests (exact McNemar, same items and reruns)",
        "",
        "| Split | Shots | A | B | shared items | only A correct | only B correct | p |",
        "| --- | ---: | --- | --- | ---: | ---: | ---: | ---: |",
    ]
    for t in tests:
        shots = "—" if t.shots == 0 else str(t.shots)
        lines.append(f"| {t.split} | {shots} | {t.a} | {t.b} | {t.shared} | {t.a_only} | "
                     f"{t.b_only} | {t.p:.3g} |")
    repaired = sum(r.repaired for r in rows)
    lines += [
        "",
        f"Constrained answers cut by the token limit and closed by `nl2tl.complete_cut_answer`: "
        f"{repaired} (they count as produced by the method).",
        "",
    ]
    return "\n".join(lines)


def write_summary(out: str | Path) -> str:
    """Regenerate ``<out>/summary.md`` from ``<out>/items.csv``; returns the text."""
    folder = Path(out)
    rows = read_rows(folder / ITEMS_CSV)
    text = markdown_summary(rows, source=str(folder / ITEMS_CSV))
    write_atomic(folder / SUMMARY_MD, text)
    return text


# ------------------------------------------------------------------------------------ coverage


def coverage(items: Sequence[NaviItem], model: LlamaCppModel | None = None) -> dict[str, Any]:
    """Share of distinct ground-truth formulas the parser reads and the grammar accepts.

    Grammar acceptance is decided by llama.cpp's own grammar engine (the one constrained
    decoding uses) when a model is given, fed the formula text token by token.
    """
    formulas: dict[str, NaviItem] = {}
    for item in items:
        formulas.setdefault(item.ltl, item)
    parsed = 0
    accepted = 0
    failures: list[str] = []
    for text, item in formulas.items():
        try:
            ground_truth(item)
            parsed += 1
        except Exception as exc:  # report, do not stop: the figure is the point
            failures.append(f"parse: {text}: {exc}")
        if model is not None:
            if model.grammar_accepts(ltl_gbnf(item.props), text):
                accepted += 1
            else:
                failures.append(f"grammar: {text}")
    total = len(formulas)
    return {
        "distinct_formulas": total,
        "parsed": parsed,
        "parsed_pct": 100.0 * parsed / total,
        "grammar_accepted": accepted if model is not None else None,
        "grammar_pct": 100.0 * accepted / total if model is not None else None,
        "failures": failures,
    }


# ---------------------------------------------------------------------------------- crosscheck


def _canonical_instances(items: Sequence[NaviItem]) -> dict[eq.Ltl, list[tuple[str, ...]]]:
    """Distinct ground truths grouped by shape (props renamed p0, p1, ...) -> their prop tuples."""
    groups: dict[eq.Ltl, list[tuple[str, ...]]] = defaultdict(list)
    seen: set[str] = set()
    for item in items:
        if item.ltl in seen:
            continue
        seen.add(item.ltl)
        ltl = eq.to_ltl(ground_truth(item))
        props = tuple(eq.props_of(ltl))
        (shape,) = eq.canonical(ltl)
        groups[shape].append(props)
    return groups


def canonical_pairs(items: Sequence[NaviItem]) -> tuple[int, int, Counter]:
    """All unordered pairs of distinct ground truths, reduced to jointly renamed pairs.

    Renaming the propositions of a pair injectively preserves (non-)equivalence, so every pair
    is decided by deciding its canonical representative. Returns (#formulas, #pairs, Counter of
    canonical pair -> how many original pairs it stands for).
    """
    import numpy as np

    groups = _canonical_instances(items)
    shapes = list(groups)
    ids: dict[str, int] = {}
    arrays = []
    for shape in shapes:
        rows = [[ids.setdefault(p, len(ids)) for p in props] for props in groups[shape]]
        arrays.append(np.array(rows, dtype=np.int64))
    counts: Counter = Counter()
    n_formulas = sum(len(v) for v in groups.values())
    for i, shape_a in enumerate(shapes):
        a = arrays[i]
        for j in range(i, len(shapes)):
            shape_b = shapes[j]
            b = arrays[j]
            # code[x, y] encodes which props of b[y] equal which props of a[x]
            code = np.zeros((len(a), len(b)), dtype=np.int64)
            bit = 0
            for pb in range(b.shape[1]):
                for pa in range(a.shape[1]):
                    code |= (b[None, :, pb] == a[:, None, pa]).astype(np.int64) << bit
                    bit += 1
            if i == j:
                mask = ~np.eye(len(a), dtype=bool) & np.triu(np.ones((len(a), len(a)), bool))
                values = code[mask]
            else:
                values = code.ravel()
            for value, count in zip(*np.unique(values, return_counts=True), strict=True):
                pair = _pair_from_code(shape_a, a.shape[1], shape_b, b.shape[1], int(value))
                counts[pair] += int(count)
    n_pairs = sum(counts.values())
    return n_formulas, n_pairs, counts


def _pair_from_code(shape_a: eq.Ltl, na: int, shape_b: eq.Ltl, nb: int, code: int) -> tuple:
    """The canonical (a, b) pair: bit (pb * na + pa) of ``code`` says b's p<pb> is a's p<pa>."""
    mapping = {}
    for pb in range(nb):
        same = [pa for pa in range(na) if code >> (pb * na + pa) & 1]
        mapping[f"p{pb}"] = f"a{same[0]}" if same else f"b{pb}"
    a = eq.rename(shape_a, {f"p{pa}": f"a{pa}" for pa in range(na)})
    return eq.canonical(a, eq.rename(shape_b, mapping))


def crosscheck(
    items: Sequence[NaviItem], *, sample: int | None = None, seed: int = 0, progress: bool = True
) -> dict[str, Any]:
    """lbt equivalence vs lasso brute force on every canonical pair (or a random sample)."""
    import random

    from tqdm import tqdm

    n_formulas, n_pairs, counts = canonical_pairs(items)
    pairs = sorted(counts, key=repr)
    if sample is not None and sample < len(pairs):
        pairs = random.Random(seed).sample(pairs, sample)
    disagreements = []
    equivalent_pairs = 0
    equivalent_original = 0
    start = time.perf_counter()
    signatures: dict[tuple, Any] = {}

    def signature(ltl: eq.Ltl, props: tuple[str, ...]) -> Any:
        key = (ltl, props)
        if key not in signatures:
            signatures[key] = eq.lasso_signature(ltl, list(props), LASSO_LENGTH[len(props)])
        return signatures[key]

    for a, b in tqdm(pairs, disable=not progress, unit="pair", dynamic_ncols=True):
        props = tuple(sorted(set(eq.props_of(a)) | set(eq.props_of(b))))
        by_lasso = bool((signature(a, props) == signature(b, props)).all())
        by_lbt = eq.equivalent(a, b)
        equivalent_pairs += by_lbt
        equivalent_original += counts[(a, b)] if by_lbt else 0
        if by_lasso != by_lbt:
            disagreements.append((a, b, by_lbt, by_lasso))
    return {
        "distinct_formulas": n_formulas,
        "pairs": n_pairs,
        "canonical_pairs": len(counts),
        "checked": len(pairs),
        "equivalent": equivalent_pairs,
        "equivalent_original_pairs": equivalent_original,
        "disagreements": disagreements,
        "seconds": time.perf_counter() - start,
    }


# ----------------------------------------------------------------------------------------- CLI


def _int_list(text: str) -> list[int]:
    try:
        values = [int(v) for v in text.split(",") if v.strip()]
    except ValueError as exc:
        raise argparse.ArgumentTypeError(
            f"expected comma-separated integers, got {text!r}"
        ) from exc
    if not values or min(values) < 0:
        raise argparse.ArgumentTypeError("shot counts must be non-negative integers")
    if max(values) > SHOT_POOL:
        raise argparse.ArgumentTypeError(f"at most {SHOT_POOL} shots (the reserved shot pool)")
    return values


def _variant_list(text: str) -> list[Variant]:
    try:
        return [Variant.parse(v) for v in text.split(",") if v.strip()]
    except ValueError as exc:
        raise argparse.ArgumentTypeError(str(exc)) from exc


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="bench_nl2ltl",
        description="NL->LTL translation benchmark (paper Table I) on the navi dataset. "
        "Resumable: rows already in <out>/items.csv are skipped.",
    )
    parser.add_argument(
        "mode", nargs="?", default="run", choices=("run", "summarize", "coverage", "crosscheck")
    )
    parser.add_argument("target", nargs="?", default=None,
                        help="summarize: the results folder (default: --out)")
    parser.add_argument(
        "--variants",
        type=_variant_list,
        default=_variant_list(",".join(PAPER_VARIANTS)),
        help="comma-separated: F, F+P, F+C, F+P+C (the paper's), +L (oracle lifting), +R "
        "(retrieved shots), NN-copy, lookup (no-LLM baselines); default: F,F+P,F+C,F+P+C",
    )
    parser.add_argument("--shots", type=_int_list, default=[20, 5],
                        help="shot counts, run in this order (default: 20,5)")
    parser.add_argument("--n", type=int, default=500, help="items per rerun (default 500)")
    parser.add_argument("--reruns", type=int, default=3, help="reruns with new items and shots")
    parser.add_argument("--split", choices=SPLITS, default="random",
                        help="random: the paper's draw; disjoint: template-disjoint (for +R)")
    parser.add_argument("--model", default=None, help="GGUF path (default: Gemma 3 270M base)")
    parser.add_argument("--data", default=None, help="navi jsonl (default: data/nl2ltl/navi)")
    parser.add_argument("--out", default="docs/results/exp1", help="results folder")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--threads", type=int, default=None, help="llama.cpp threads")
    parser.add_argument("--max-tokens", type=int, default=64)
    parser.add_argument("--sample", type=int, default=None, help="crosscheck: only this many pairs")
    parser.add_argument("--no-progress", action="store_true")
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    args = build_parser().parse_args(argv)
    logging.basicConfig(level=logging.WARNING, format="%(levelname)s %(name)s: %(message)s")
    try:
        if args.mode == "summarize":
            folder = Path(args.target or args.out)
            if not (folder / ITEMS_CSV).is_file():
                raise ValueError(f"no {ITEMS_CSV} in {folder}")
            print(write_summary(folder))
            return 0
        try:
            items = load_navi(args.data)
        except DatasetError as exc:
            print(f"error: {exc}", file=sys.stderr)
            return 2
        if args.mode == "crosscheck":
            return _main_crosscheck(args, items)
        if args.mode == "coverage":
            return _main_coverage(LlamaCppModel(args.model, n_threads=args.threads), items)
        return _main_run(args, items, argv)
    except (LanguageModelError, eq.LtlEquivalenceError, ValueError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("interrupted (rows so far are kept; rerun the same command to resume)",
              file=sys.stderr)
        return 130


def _main_coverage(model: LlamaCppModel, items: Sequence[NaviItem]) -> int:
    report = coverage(items, model)
    print(
        f"distinct ground-truth formulas: {report['distinct_formulas']}; parsed by stl_planner: "
        f"{report['parsed']} ({report['parsed_pct']:.2f} %); accepted by the grammar: "
        f"{report['grammar_accepted']} ({report['grammar_pct']:.2f} %)"
    )
    for failure in report["failures"][:20]:
        print("  " + failure)
    return 0 if not report["failures"] else 1


def _main_crosscheck(args: argparse.Namespace, items: Sequence[NaviItem]) -> int:
    report = crosscheck(items, sample=args.sample, seed=args.seed, progress=not args.no_progress)
    print(
        f"{report['distinct_formulas']} distinct ground truths, {report['pairs']} unordered pairs "
        f"= {report['canonical_pairs']} canonical (jointly renamed) pairs; checked "
        f"{report['checked']}: {report['equivalent']} equivalent (standing for "
        f"{report['equivalent_original_pairs']} original pairs), "
        f"{len(report['disagreements'])} disagreements between lbt and the lasso check "
        f"({report['seconds']:.0f} s)"
    )
    for a, b, by_lbt, by_lasso in report["disagreements"][:20]:
        print(f"  lbt={by_lbt} lasso={by_lasso}: {a} vs {b}")
    return 0 if not report["disagreements"] else 1


def _main_run(args: argparse.Namespace, items: Sequence[NaviItem], argv: Sequence[str]) -> int:
    if args.n < 1 or args.reruns < 1:
        raise ValueError("--n and --reruns must be >= 1")
    out = Path(args.out)
    store = ResultStore(out / ITEMS_CSV)
    cells = plan(args.split, args.variants, args.shots, args.reruns)
    print("scripts/bench_nl2ltl " + " ".join(shlex.quote(a) for a in argv), file=sys.stderr)
    try:
        added = run_cells(
            items,
            cells,
            args.n,
            store,
            model_factory=lambda: LlamaCppModel(args.model, n_threads=args.threads),
            seed=args.seed,
            max_tokens=args.max_tokens,
            progress=not args.no_progress,
            on_progress=lambda: write_summary(out),
        )
    finally:
        store.close()
    text = write_summary(out)
    print(text)
    print(f"{added} new rows; per-item CSV: {out / ITEMS_CSV}; summary: {out / SUMMARY_MD}")
    bad = [r for r in store.rows if "C" in r.variant.split("+") and not r.valid_grounded]
    if bad:
        print(f"WARNING: {len(bad)} constrained answers are not grounded-valid", file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main())
