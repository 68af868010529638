"""The navigation NL-LTL dataset (Wang et al. 2021, NL2TL's refined copy) in this project's syntax.

Why a module of its own: the benchmark, the tests and the help protocol's few-shot pool all need
the same cleaned view of the raw rows. Cleaning means:

* a grounded proposition is a run of adjacent ``*_v`` / ``*_n`` tokens (``go_to_v waste_basket_n``);
  each run becomes one identifier (``go_to_waste_basket``) the stl_planner grammar accepts;
* word operators become the stl_planner LTL syntax (``finally`` -> ``F(..)``, ``negation`` ->
  ``~``, ``imply`` -> ``->`` ...);
* the 26 rows whose lifted formula is malformed (``F ( prop_1 prop_2 )``: a noun mis-tagged as a
  verb) are repaired by aligning the lifted and grounded formulas: one phrase per grounded run;
* exact duplicates (395 rows; ids are not unique) are dropped: one item per distinct sentence.
"""

from __future__ import annotations

import json
import random
import re
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

from help_agent.nl2tl import lift, rename_props

NAVI_FILE = "navi_total_refined.jsonl"

_WORD_OPERATORS = {
    "finally": "F",
    "globally": "G",
    "negation": "~",
    "until": "U",
    "and": "&",
    "or": "|",
    "imply": "->",
}
_LIFTED_OPERATORS = {"F": "F", "G": "G", "-": "~", "U": "U", "&": "&", "|": "|", "->": "->"}
_UNARY = {"F", "G", "~"}
_PROP_TOKEN = re.compile(r"^[a-z_']+_[vn]$")
_LIFTED_PROP = re.compile(r"^prop_\d+$")


class DatasetError(ValueError):
    """A data file is missing or a row cannot be converted."""


@dataclass(frozen=True)
class NaviItem:
    """One distinct NL-LTL pair.

    ``phrases`` pairs each proposition phrase of ``sentence`` with its identifier, which is what
    lifted translation replaces by placeholders before the language model sees the sentence.
    """

    row: int
    source_id: int
    sentence: str
    ltl: str
    props: tuple[str, ...]
    phrases: tuple[tuple[str, str], ...]


def identifier(tokens: Sequence[str]) -> str:
    """``["go_to_v", "waste_basket_n"]`` -> ``go_to_waste_basket`` (a grammar identifier)."""
    words = []
    for token in tokens:
        stem = token[:-2] if token.endswith(("_v", "_n")) else token
        words.append(re.sub(r"[^a-z0-9_]", "", stem.lower()))
    name = "_".join(w for w in words if w)
    if not re.fullmatch(r"[a-z_][a-z0-9_]*", name):
        raise DatasetError(f"cannot build an identifier from {tokens!r}")
    return name


def _split_runs(tokens: Sequence[str], is_prop) -> list[tuple[str, list[str]]]:
    """Group a token list into ('op', [tok]) and ('prop', [run of prop tokens]) pieces."""
    pieces: list[tuple[str, list[str]]] = []
    for token in tokens:
        if is_prop(token):
            if pieces and pieces[-1][0] == "prop":
                pieces[-1][1].append(token)
            else:
                pieces.append(("prop", [token]))
        else:
            pieces.append(("op", [token]))
    return pieces


def _render(pieces: Sequence[tuple[str, str]]) -> str:
    """Join converted tokens into the compact text form used in prompts: ``F(a) & G(~(b))``."""
    out: list[str] = []
    for kind, text in pieces:
        if kind == "op" and text in {"&", "|", "->", "U"}:
            out.append(f" {text} ")
        else:
            out.append(text)
    return "".join(out)


def convert_row(raw: dict, row: int) -> NaviItem:
    """Convert one raw jsonl row; raises ``DatasetError`` with the row number when it cannot."""
    try:
        grounded = _split_runs(raw["ltl"], lambda t: bool(_PROP_TOKEN.match(t)))
        lifted = _split_runs(raw["logic_ltl"], lambda t: bool(_LIFTED_PROP.match(t)))
        props_meta = raw["propositions"]
        sentence_tokens = list(raw["sentence"])
    except (KeyError, TypeError) as exc:
        raise DatasetError(f"row {row}: missing field {exc}") from exc
    if len(grounded) != len(lifted):
        raise DatasetError(f"row {row}: grounded and lifted formulas do not align")

    rendered: list[tuple[str, str]] = []
    props: list[str] = []
    phrases: dict[str, str] = {}
    for (g_kind, g_tokens), (l_kind, l_tokens) in zip(grounded, lifted, strict=True):
        if g_kind != l_kind:
            raise DatasetError(f"row {row}: grounded and lifted formulas do not align")
        if g_kind == "op":
            word = g_tokens[0]
            if word in ("(", ")"):
                symbol = word
            elif word in _WORD_OPERATORS and _WORD_OPERATORS[word] == _LIFTED_OPERATORS.get(
                l_tokens[0]
            ):
                symbol = _WORD_OPERATORS[word]
            else:
                raise DatasetError(f"row {row}: unexpected operator {word!r}/{l_tokens[0]!r}")
            rendered.append(("op", symbol))
            continue
        name = identifier(g_tokens)
        spans = []
        for placeholder in l_tokens:
            meta = props_meta[placeholder]
            spans.append(tuple(meta["span"]))
        spans.sort()
        for (_, end), (start, _) in zip(spans, spans[1:], strict=False):
            if end != start:
                raise DatasetError(f"row {row}: proposition spans of {name} are not contiguous")
        phrase = " ".join(sentence_tokens[spans[0][0] : spans[-1][1]])
        if not phrase:
            raise DatasetError(f"row {row}: empty phrase for {name}")
        phrases.setdefault(phrase, name)
        if name not in props:
            props.append(name)
        rendered.append(("prop", name))

    # "F" "(" ... ")": the unary operator binds to the parenthesised group that follows it.
    text = _render(rendered)
    return NaviItem(
        row=row,
        source_id=int(raw.get("id", -1)),
        sentence=" ".join(sentence_tokens),
        ltl=text,
        props=tuple(props),
        phrases=tuple(phrases.items()),
    )


def default_data_dir() -> Path:
    """The dataset folder ``data/nl2ltl`` of this package: installed share, else the source."""
    try:
        from ament_index_python.packages import PackageNotFoundError, get_package_share_directory
        try:
            share = Path(get_package_share_directory("warehouse_experiments")) / "data" / "nl2ltl"
            if share.is_dir():
                return share
        except (PackageNotFoundError, OSError):  # not installed / no AMENT_PREFIX_PATH
            pass
    except ImportError:
        pass
    for parent in Path(__file__).resolve().parents:
        candidate = parent / "data" / "nl2ltl"
        if candidate.is_dir():
            return candidate
    return Path(__file__).resolve().parents[2] / "data" / "nl2ltl"


def load_navi(path: str | Path | None = None) -> list[NaviItem]:
    """All distinct items of the navi set, in file order (first occurrence of each sentence)."""
    file = Path(path) if path is not None else default_data_dir() / "navi" / NAVI_FILE
    if file.is_dir():
        file = file / NAVI_FILE
    if not file.is_file():
        raise DatasetError(
            f"navi dataset not found at {file}; it ships in the repository under "
            f"ros2_ws/src/warehouse_experiments/data/nl2ltl/navi/{NAVI_FILE}"
        )
    items: list[NaviItem] = []
    seen: set[str] = set()
    with file.open(encoding="utf-8") as handle:
        for row, line in enumerate(handle):
            if not line.strip():
                continue
            try:
                raw = json.loads(line)
            except json.JSONDecodeError as exc:
                raise DatasetError(f"{file}:{row + 1}: not JSON ({exc.msg})") from exc
            item = convert_row(raw, row)
            if item.sentence in seen:
                continue
            seen.add(item.sentence)
            items.append(item)
    return items


def lifted_pair(item: NaviItem, formula_text: str | None = None) -> tuple[str, str]:
    """The item's (lifted sentence, lifted formula), consistent with ``lift`` on a query.

    ``formula_text`` replaces ``item.ltl`` (e.g. the parser's canonical print of it).
    """
    sentence, placeholders = lift(item.sentence, item.phrases)
    inverse = {name: placeholder for placeholder, name in placeholders.items()}
    missing = [p for p in item.props if p not in inverse]
    if missing:
        raise DatasetError(f"row {item.row}: phrases of {missing} not found in the sentence")
    return sentence, rename_props(formula_text or item.ltl, inverse)


@dataclass(frozen=True)
class Split:
    """One rerun's draw: the evaluated items and the pool few-shot examples may come from."""

    evaluated: list[NaviItem]
    shots: list[NaviItem]
    pool: list[NaviItem]


def sample_split(items: Sequence[NaviItem], n: int, n_shots: int, seed: int) -> Split:
    """Draw ``n`` items to evaluate and ``n_shots`` examples from the rest.

    Shots come only from items that are not evaluated (items are distinct sentences, so no
    evaluated sentence can leak into a prompt). ``pool`` is every non-evaluated item, for
    retrieval of per-item examples.
    """
    if n < 1 or n_shots < 0:
        raise ValueError("n must be >= 1 and n_shots >= 0")
    if n + n_shots > len(items):
        raise ValueError(f"n + shots = {n + n_shots} exceeds the {len(items)} items available")
    rng = random.Random(seed)
    order = list(range(len(items)))
    rng.shuffle(order)
    evaluated = [items[i] for i in order[:n]]
    pool = [items[i] for i in order[n:]]
    shots = pool[:n_shots]
    return Split(evaluated=evaluated, shots=shots, pool=pool)


def protocol_split(items: Sequence[NaviItem], n: int, n_shots: int, seed: int) -> Split:
    """The paper's protocol draw, stable under growing ``n`` (so a run can be extended).

    One shuffle per seed: its first ``n_shots`` items are the few-shot examples (a k-shot
    prompt uses the first k of them), the next ``n`` are evaluated. Raising ``n`` keeps the
    shots and the items already evaluated; ``pool`` is every item that is not evaluated.
    """
    if n < 1 or n_shots < 0:
        raise ValueError("n must be >= 1 and n_shots >= 0")
    if n + n_shots > len(items):
        raise ValueError(f"n + shots = {n + n_shots} exceeds the {len(items)} items available")
    order = list(range(len(items)))
    random.Random(seed).shuffle(order)
    shots = [items[i] for i in order[:n_shots]]
    evaluated = [items[i] for i in order[n_shots : n_shots + n]]
    taken = set(order[n_shots : n_shots + n])
    pool = [items[i] for i in order if i not in taken]
    return Split(evaluated=evaluated, shots=shots, pool=pool)


def templates(item: NaviItem) -> tuple[str, str]:
    """(lifted sentence, lifted formula): the item's template, proposition names lifted away."""
    return lifted_pair(item)


def template_disjoint_split(
    items: Sequence[NaviItem], n: int, seed: int, *, held_out: float = 0.25
) -> Split:
    """Evaluated items whose templates never occur in the retrieval pool.

    A random ``held_out`` share of the distinct lifted formulas is held out; candidates are
    the items with a held-out lifted formula; the pool is every item whose lifted formula is
    not held out AND whose lifted sentence is no candidate's lifted sentence. So no evaluated
    item shares its lifted sentence or its lifted formula with any pool item. The evaluated
    items are the first ``n`` shuffled candidates (stable under growing ``n``); ``shots`` is
    empty (retrieval picks each item's examples from ``pool``).
    """
    if n < 1 or not 0.0 < held_out < 1.0:
        raise ValueError("n must be >= 1 and 0 < held_out < 1")
    keys = [templates(item) for item in items]
    formulas = sorted({f for _, f in keys})
    rng = random.Random(seed)
    rng.shuffle(formulas)
    held = set(formulas[: max(1, round(held_out * len(formulas)))])
    candidates = [i for i, (_, f) in enumerate(keys) if f in held]
    rng.shuffle(candidates)
    if n > len(candidates):
        raise ValueError(f"n = {n} exceeds the {len(candidates)} held-out-template items")
    candidate_sentences = {keys[i][0] for i in candidates}
    pool = [
        item
        for item, (s, f) in zip(items, keys, strict=True)
        if f not in held and s not in candidate_sentences
    ]
    return Split(evaluated=[items[i] for i in candidates[:n]], shots=[], pool=pool)
