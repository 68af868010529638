"""Experiment 1: NL->LTL translation benchmark (the paper's Table I) on the navi dataset.

Variants (the paper's ablation, plus ours): ``F`` few-shot; ``+P`` grammar text in the prompt;
``+C`` grammar-constrained decoding; ``+L`` lifted translation (proposition phrases replaced by
placeholders before the model, names restored after); ``+R`` retrieved shots (the k pool items
whose lifted sentences are most similar to the query, instead of one random set).

Validity = share of answers that parse with the stl_planner parser using only the item's
propositions. Accuracy = share equivalent to the ground truth under LTL semantics (lbt +
emptiness check, ``warehouse_experiments.exp1.ltl_equivalence``).

Modes: ``run`` (default) the benchmark; ``coverage`` the share of the dataset's ground-truth
formulas the stl_planner grammar accepts and the parser reads; ``crosscheck`` the automaton
equivalence checker against the lasso brute force on all pairs of distinct ground truths.
"""

from __future__ import annotations

import argparse
import csv
import dataclasses
import functools
import logging
import shlex
import statistics
import sys
import time
from collections import Counter, defaultdict
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from warehouse_experiments.exp1 import ltl_equivalence as eq
from help_agent.llm import LanguageModel, LanguageModelError, LlamaCppModel
from warehouse_experiments.exp1.dataset import (
    DatasetError,
    NaviItem,
    lifted_pair,
    load_navi,
    sample_split,
)
from help_agent.nl2tl import Translation, lift, translate, translate_lifted

LOGGER = logging.getLogger("warehouse_experiments.exp1.benchmark")
PAPER_NOTE = (
    "Paper (Choe et al., Table I, navi set): grammar-constrained decoding gives 100 % valid "
    "formulas; accuracy ranges over the variants and shot counts from 57-77 % (Gemma 3 27B) and "
    "64-93 % (GPT-4). The per-cell numbers were not available to us, so only these ranges are "
    "quoted."
)
ALL_VARIANTS = ("F", "F+P", "F+C", "F+P+C", "F+P+C+L", "F+P+C+L+R")
_FLAG_ORDER = "FPCLR"
#: lasso words |u| + |v| <= this per number of propositions (4 props: 12,816 words)
LASSO_LENGTH = {0: 8, 1: 8, 2: 6, 3: 4, 4: 3}


# ------------------------------------------------------------------------------------ variants


@dataclass(frozen=True)
class Variant:
    """One method variant; the name is its flags joined by '+' in the order F, P, C, L, R."""

    prompt_grammar: bool
    constrained: bool
    lifted: bool
    retrieved: bool

    @property
    def name(self) -> str:
        flags = ["F"]
        flags += ["P"] if self.prompt_grammar else []
        flags += ["C"] if self.constrained else []
        flags += ["L"] if self.lifted else []
        flags += ["R"] if self.retrieved else []
        return "+".join(flags)

    @staticmethod
    def parse(text: str) -> Variant:
        flags = [f.strip().upper() for f in text.split("+") if f.strip()]
        unknown = [f for f in flags if len(f) != 1 or f not in _FLAG_ORDER]
        if not flags or flags[0] != "F" or unknown or len(set(flags)) != len(flags):
            raise ValueError(
                f"bad variant {text!r}: use F followed by any of +P (grammar in prompt), "
                "+C (constrained decoding), +L (lifted), +R (retrieved shots), e.g. F+P+C"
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


@functools.lru_cache(maxsize=8192)
def ground_truth(item: NaviItem) -> Any:
    from stl_planner import parser

    return parser.parse(item.ltl, regions=list(item.props))


def example_pair(item: NaviItem, lifted: bool) -> tuple[str, str]:
    """A few-shot example; the formula is printed canonically, as the parser prints it."""
    text = str(ground_truth(item))
    return lifted_pair(item, text) if lifted else (item.sentence, text)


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
        self._features = [_features(lifted_pair(item)[0]) for item in self.pool]

    def nearest(self, query_lifted: str, k: int) -> list[NaviItem]:
        """The k most similar pool items, least similar first (the best sits next to the query)."""
        query = _features(query_lifted)
        scored = []
        for i, feats in enumerate(self._features):
            union = len(query | feats)
            scored.append((len(query & feats) / union if union else 0.0, -i))
        best = sorted(scored, reverse=True)[:k]
        return [self.pool[-neg_i] for _, neg_i in reversed(best)]


# ------------------------------------------------------------------------------------- running


@dataclass
class ItemResult:
    """One evaluated item of one (rerun, variant, shots) cell: a row of the per-item CSV."""

    rerun: int
    variant: str
    shots: int
    row: int
    source_id: int
    sentence: str
    ground_truth: str
    output: str
    valid: bool
    accurate: bool
    error: str
    seconds: float
    prompt_tokens: int
    completion_tokens: int
    repaired: bool = False


def translate_item(
    model: LanguageModel,
    item: NaviItem,
    variant: Variant,
    examples: Sequence[NaviItem],
    *,
    prompt_grammar: str | None,
    max_tokens: int,
) -> Translation:
    """Run one variant on one item through the shared nl2tl code path."""
    if variant.lifted:
        return translate_lifted(
            model,
            item.sentence,
            item.phrases,
            [example_pair(e, lifted=True) for e in examples],
            grammar_for=(lambda names: ltl_gbnf(tuple(names))) if variant.constrained else None,
            grammar_in_prompt=prompt_grammar,
            regions=list(item.props),
            max_tokens=max_tokens,
        )
    return translate(
        model,
        item.sentence,
        [example_pair(e, lifted=False) for e in examples],
        gbnf=ltl_gbnf(item.props) if variant.constrained else None,
        grammar_in_prompt=prompt_grammar,
        regions=list(item.props),
        max_tokens=max_tokens,
    )


def score(item: NaviItem, translation: Translation) -> tuple[bool, str]:
    """(accurate, error): equivalence to the ground truth; checker failures count as wrong."""
    if not translation.valid:
        return False, translation.error
    try:
        return eq.equivalent(translation.formula, ground_truth(item)), ""
    except eq.LtlEquivalenceError as exc:
        return False, f"equivalence check failed: {exc}"


def run_benchmark(
    model: LanguageModel,
    items: Sequence[NaviItem],
    variants: Sequence[Variant],
    shots: Sequence[int],
    n: int,
    reruns: int,
    *,
    seed: int = 0,
    max_tokens: int = 96,
    progress: bool = True,
    on_result: Callable[[ItemResult], None] | None = None,
) -> list[ItemResult]:
    """All cells x reruns. Each rerun draws new items and new shots (never from its items)."""
    from tqdm import tqdm

    prompt_grammar = ltl_gbnf(None) if any(v.prompt_grammar for v in variants) else None
    results: list[ItemResult] = []
    total = reruns * len(variants) * len(shots) * n
    bar = tqdm(total=total, unit="item", disable=not progress, dynamic_ncols=True)
    for rerun in range(reruns):
        split = sample_split(items, n, max(shots), seed + rerun)
        retriever = Retriever(split.pool) if any(v.retrieved for v in variants) else None
        for variant in variants:
            for k in shots:
                bar.set_description(f"rerun {rerun + 1}/{reruns} {variant.name} {k}-shot")
                correct = 0
                for done, item in enumerate(split.evaluated, start=1):
                    if variant.retrieved and retriever is not None:
                        examples = retriever.nearest(lift(item.sentence, item.phrases)[0], k)
                    else:
                        examples = split.shots[:k]
                    translation = translate_item(
                        model,
                        item,
                        variant,
                        examples,
                        prompt_grammar=prompt_grammar if variant.prompt_grammar else None,
                        max_tokens=max_tokens,
                    )
                    accurate, error = score(item, translation)
                    correct += accurate
                    result = ItemResult(
                        rerun=rerun,
                        variant=variant.name,
                        shots=k,
                        row=item.row,
                        source_id=item.source_id,
                        sentence=item.sentence,
                        ground_truth=item.ltl,
                        output=translation.text,
                        valid=translation.valid,
                        accurate=accurate,
                        error=error,
                        seconds=round(translation.seconds, 4),
                        prompt_tokens=translation.prompt_tokens,
                        completion_tokens=translation.completion_tokens,
                        repaired=translation.repaired,
                    )
                    results.append(result)
                    if on_result is not None:
                        on_result(result)
                    bar.set_postfix(acc=f"{correct / done:.0%}")
                    bar.update(1)
    bar.close()
    return results


# ------------------------------------------------------------------------------------- summary


@dataclass(frozen=True)
class Cell:
    """Mean ± std over reruns of one (variant, shots) cell."""

    variant: str
    shots: int
    validity: tuple[float, float]
    accuracy: tuple[float, float]
    seconds: float
    runs: int
    items: int
    repaired: int = 0


def _mean_std(values: Sequence[float]) -> tuple[float, float]:
    mean = statistics.fmean(values)
    return mean, statistics.stdev(values) if len(values) > 1 else 0.0


def summarize(results: Sequence[ItemResult]) -> list[Cell]:
    by_run: dict[tuple[str, int], dict[int, list[ItemResult]]] = defaultdict(
        lambda: defaultdict(list)
    )
    for r in results:
        by_run[(r.variant, r.shots)][r.rerun].append(r)
    order = {v: i for i, v in enumerate(ALL_VARIANTS)}
    cells = []
    for (variant, k), runs in sorted(
        by_run.items(), key=lambda kv: (order.get(kv[0][0], 99), kv[0][0], kv[0][1])
    ):
        validity = [100.0 * sum(r.valid for r in rs) / len(rs) for rs in runs.values()]
        accuracy = [100.0 * sum(r.accurate for r in rs) / len(rs) for rs in runs.values()]
        seconds = statistics.fmean(r.seconds for rs in runs.values() for r in rs)
        cells.append(
            Cell(
                variant=variant,
                shots=k,
                validity=_mean_std(validity),
                accuracy=_mean_std(accuracy),
                seconds=seconds,
                runs=len(runs),
                items=sum(len(rs) for rs in runs.values()),
                repaired=sum(r.repaired for rs in runs.values() for r in rs),
            )
        )
    return cells


def _pm(value: tuple[float, float], runs: int) -> str:
    return f"{value[0]:.1f} ± {value[1]:.1f}" if runs > 1 else f"{value[0]:.1f}"


def _paper_cell(variant: str) -> tuple[str, str]:
    if variant in ("F", "F+P", "F+C", "F+P+C"):
        validity = "100" if "C" in variant.split("+") else "n/a†"
        return validity, "57-77 / 64-93†"
    return "—", "— (not in the paper)"


def markdown_table(cells: Sequence[Cell], *, model_name: str, command: str) -> str:
    lines = [
        f"NL->LTL on navi, model `{model_name}`; mean ± std over reruns.",
        "",
        f"Command: `{command}`",
        "",
        "| Variant | Shots | Validity % | Accuracy % | s / item | runs × items | completed* | "
        "Paper validity % | Paper accuracy % (Gemma 3 27B / GPT-4) |",
        "| --- | ---: | ---: | ---: | ---: | ---: | ---: | ---: | --- |",
    ]
    for c in cells:
        paper_validity, paper_accuracy = _paper_cell(c.variant)
        lines.append(
            f"| {c.variant} | {c.shots} | {_pm(c.validity, c.runs)} | {_pm(c.accuracy, c.runs)} | "
            f"{c.seconds:.2f} | {c.runs} × {c.items // max(c.runs, 1)} | {c.repaired} | "
            f"{paper_validity} | {paper_accuracy} |"
        )
    lines += [
        "",
        "*completed: constrained answers cut off by the token limit (the model looped) and "
        "finished by `nl2tl.complete_cut_answer` (longest prefix closed by an atom and `)`); they "
        "count as valid and are almost never accurate.",
        "",
        "†" + PAPER_NOTE,
        "",
    ]
    return "\n".join(lines)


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
    return values


def _variant_list(text: str) -> list[Variant]:
    try:
        return [Variant.parse(v) for v in text.split(",") if v.strip()]
    except ValueError as exc:
        raise argparse.ArgumentTypeError(str(exc)) from exc


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="bench_nl2ltl",
        description="NL->LTL translation benchmark (paper Table I) on the navi dataset.",
    )
    parser.add_argument(
        "mode", nargs="?", default="run", choices=("run", "coverage", "crosscheck", "table")
    )
    parser.add_argument(
        "--variants",
        type=_variant_list,
        default=_variant_list("F,F+P,F+C,F+P+C"),
        help="comma-separated, from F, F+P, F+C, F+P+C, plus +L (lifted) and +R (retrieved "
        "shots), e.g. F+P+C+L,F+P+C+L+R (default: F,F+P,F+C,F+P+C)",
    )
    parser.add_argument("--shots", type=_int_list, default=[5, 20], help="default: 5,20")
    parser.add_argument("--n", type=int, default=500, help="items per run (default 500)")
    parser.add_argument("--reruns", type=int, default=3, help="reruns with new items and shots")
    parser.add_argument("--model", default=None, help="GGUF path (default: Gemma 3 270M base)")
    parser.add_argument("--data", default=None, help="navi jsonl (default: data/nl2ltl/navi)")
    parser.add_argument("--out", default="results/nl2ltl", help="output folder")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--threads", type=int, default=None, help="llama.cpp threads")
    parser.add_argument("--max-tokens", type=int, default=96)
    parser.add_argument("--sample", type=int, default=None, help="crosscheck: only this many pairs")
    parser.add_argument("--csv", default=None, help="table: re-render the summary of this CSV")
    parser.add_argument("--no-progress", action="store_true")
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    args = build_parser().parse_args(argv)
    args.argv = argv
    logging.basicConfig(level=logging.WARNING, format="%(levelname)s %(name)s: %(message)s")
    try:
        items = load_navi(args.data)
    except DatasetError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    try:
        if args.mode == "table":
            return _main_table(args)
        if args.mode == "crosscheck":
            return _main_crosscheck(args, items)
        model = LlamaCppModel(args.model, n_threads=args.threads)
        if args.mode == "coverage":
            return _main_coverage(model, items)
        return _main_run(args, model, items)
    except (LanguageModelError, eq.LtlEquivalenceError, ValueError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("interrupted", file=sys.stderr)
        return 130


def read_results(path: str | Path) -> list[ItemResult]:
    """Per-item CSV written by a run -> results (to re-render a summary)."""
    types = {f.name: f.type for f in dataclasses.fields(ItemResult)}
    results = []
    with Path(path).open(encoding="utf-8", newline="") as handle:
        for row in csv.DictReader(handle):
            values: dict[str, Any] = {}
            for name, kind in types.items():
                raw = row.get(name, "")
                if kind in ("bool", bool):
                    values[name] = raw == "True"
                elif kind in ("int", int):
                    values[name] = int(raw or 0)
                elif kind in ("float", float):
                    values[name] = float(raw or 0.0)
                else:
                    values[name] = raw
            results.append(ItemResult(**values))
    return results


def _main_table(args: argparse.Namespace) -> int:
    if not args.csv:
        raise ValueError("table needs --csv PATH (a per-item CSV of an earlier run)")
    results = read_results(args.csv)
    name = args.model or "gemma-3-270m-q4_k_m.gguf"
    print(
        markdown_table(summarize(results), model_name=Path(name).name, command=f"(from {args.csv})")
    )
    return 0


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


def _main_run(args: argparse.Namespace, model: LlamaCppModel, items: Sequence[NaviItem]) -> int:
    if args.n < 1 or args.reruns < 1:
        raise ValueError("--n and --reruns must be >= 1")
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    stamp = time.strftime("%Y%m%d-%H%M%S")
    csv_path = out / f"nl2ltl_items_{stamp}.csv"
    md_path = out / f"nl2ltl_summary_{stamp}.md"
    command = "scripts/bench_nl2ltl " + " ".join(shlex.quote(a) for a in args.argv)
    fields = list(ItemResult.__dataclass_fields__)
    with csv_path.open("w", newline="", encoding="utf-8") as handle:
        writer = csv.DictWriter(handle, fieldnames=fields)
        writer.writeheader()

        def write(result: ItemResult) -> None:
            writer.writerow({f: getattr(result, f) for f in fields})
            handle.flush()

        results = run_benchmark(
            model,
            items,
            args.variants,
            args.shots,
            args.n,
            args.reruns,
            seed=args.seed,
            max_tokens=args.max_tokens,
            progress=not args.no_progress,
            on_result=write,
        )
    table = markdown_table(summarize(results), model_name=model.name, command=command)
    md_path.write_text(table, encoding="utf-8")
    print(table)
    print(f"per-item CSV: {csv_path}\nsummary: {md_path}")
    constrained_invalid = [r for r in results if "C" in r.variant.split("+") and not r.valid]
    if constrained_invalid:
        print(f"WARNING: {len(constrained_invalid)} invalid constrained answers", file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main())
