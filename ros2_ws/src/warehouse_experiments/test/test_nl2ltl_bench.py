"""The NL->LTL benchmark: variants, metrics, statistics, splits, resumability, summary."""

from __future__ import annotations

import csv
import itertools
import shutil
from dataclasses import dataclass, field

import pytest

from help_agent.llm import Generation
from help_agent.nl2tl import lift
from warehouse_experiments.exp1 import benchmark as bench
from warehouse_experiments.exp1 import ltl_equivalence as eq
from warehouse_experiments.exp1.dataset import NaviItem, lifted_pair, load_navi

needs_lbt = pytest.mark.skipif(shutil.which("lbt") is None, reason="lbt is not installed")


@pytest.fixture(scope="module")
def items():
    return load_navi()


def test_variant_names_round_trip():
    for name in bench.ALL_VARIANTS:
        assert bench.Variant.parse(name).name == name
    assert bench.Variant.parse("f+c+p").name == "F+P+C"
    assert not bench.Variant.parse("nn-copy").uses_model
    for bad in ("", "P+C", "F+X", "F+C+C", "copy"):
        with pytest.raises(ValueError):
            bench.Variant.parse(bad)


# ---------------------------------------------------------------------------------- statistics


def test_wilson_interval_known_values():
    lo, hi = bench.wilson(50, 100)
    assert lo == pytest.approx(0.4038, abs=1e-4) and hi == pytest.approx(0.5962, abs=1e-4)
    lo, hi = bench.wilson(0, 10)
    assert lo == 0.0 and hi == pytest.approx(0.2775, abs=1e-4)
    lo, hi = bench.wilson(10, 10)
    assert hi == 1.0 and lo == pytest.approx(0.7225, abs=1e-4)
    assert bench.wilson(0, 0) == (0.0, 1.0)
    with pytest.raises(ValueError):
        bench.wilson(11, 10)


def test_mcnemar_exact_known_values():
    assert bench.mcnemar_exact(0, 6) == pytest.approx(2 / 64)
    assert bench.mcnemar_exact(9, 1) == pytest.approx(2 * 11 / 1024)
    assert bench.mcnemar_exact(4, 4) == 1.0
    assert bench.mcnemar_exact(0, 0) == 1.0


def _row(variant, shots, rerun, item_id, equivalent, *, split="random", valid=True,
         grounded=True, seconds=0.5):
    return bench.Row(item_id=item_id, variant=variant, shots=shots, rerun=rerun, output="x",
                     valid_syntactic=valid, valid_grounded=grounded, equivalent=equivalent,
                     seconds=seconds, split=split)


def test_paired_tests_use_only_shared_items():
    rows = [_row("F", 5, 0, i, i < 8) for i in range(10)]
    rows += [_row("F+C", 5, 0, i, i < 2) for i in range(10)]
    rows += [_row("F+C", 5, 1, 99, True)]  # not run for F: not paired
    rows += [_row("F", 20, 0, i, True) for i in range(10)]  # other shot count: not paired
    (test,) = [t for t in bench.paired_tests(rows) if t.shots == 5]
    assert (test.a, test.b, test.shared, test.a_only, test.b_only) == ("F", "F+C", 10, 6, 0)
    assert test.p == pytest.approx(2 / 64)
    # a baseline (shots 0) is paired with the LLM variants of each shot count, on shared items
    rows += [_row("lookup", 0, 0, i, i % 2 == 0) for i in range(5)]
    rows += [_row("NN-copy", 0, 0, i, True) for i in range(5)]
    tests = {(t.shots, t.a, t.b): t for t in bench.paired_tests(rows)}
    lookup_f = tests[(5, "F", "lookup")]
    assert (lookup_f.shared, lookup_f.a_only, lookup_f.b_only) == (5, 2, 0)
    assert (20, "F", "lookup") in tests and (0, "NN-copy", "lookup") in tests
    assert (5, "NN-copy", "lookup") not in tests


def test_summary_cells_rates_and_paper_numbers():
    rows = [_row("F+C", 20, 0, i, i < 3) for i in range(4)]
    rows += [_row("F+C", 20, 1, i, i < 1, grounded=i < 2) for i in range(4)]
    rows += [_row("lookup", 0, 0, i, False, split="disjoint", valid=False, grounded=False)
             for i in range(4)]
    (f_c, lookup) = bench.summarize(rows)
    assert f_c.accuracy_runs == (75.0, 25.0) and f_c.items == 8 and f_c.equivalent == 4
    assert f_c.syntactic == 8 and f_c.grounded == 6
    assert f_c.rate(f_c.equivalent)[0] == 50.0
    assert lookup.split == "disjoint" and lookup.syntactic == 0
    text = bench.markdown_summary(rows)
    # the paper's cells, as in its appendix table, model named
    for number in ("76.73 ± 2.93", "89.73 ± 2.37", "86.00 ± 0.40", "72.27 ± 2.89",
                   "56.80 ± 8.76", "63.00 ± 5.87", "56.80 ± 4.76", "49.40 ± 5.59",
                   "64.10 ± 8.79", "92.73 ± 3.00", "99.8 ± 0.45", "99.0 ± 1.22", "1191.7 ± 14.1"):
        assert number in text
    assert "Gemma 3 27B" in text and "Gemma 3 270M" in text
    lo, hi = bench.wilson(4, 8)
    assert f"50.0 ± 35.4 (50.0 [{100 * lo:.1f}–{100 * hi:.1f}])" in text
    assert "| 20 | F+C | Gemma 3 27B | 72.27 ± 2.89 |" in text
    assert "| 20 | F | Gemma 3 27B | 86.00 ± 0.40 | 100.0 ± 0.0 | 414.9 ± 3.9 | — | not run" in text
    extension = text[text.index("## Extensions"):text.index("## Paired")]
    assert "| disjoint | lookup (no LLM" in extension and "F+C" not in extension
    assert "57-77" not in text


# ------------------------------------------------------------------------------- output checks


def _item(row, ltl, props, sentence=None, phrases=()):
    return NaviItem(row=row, source_id=row, sentence=sentence or f"s{row}", ltl=ltl, props=props,
                    phrases=phrases)


@needs_lbt
def test_syntactic_and_grounded_validity_differ():
    item = _item(0, "F(go_to_flag) & G(~avoid_bin)", ("go_to_flag", "avoid_bin"))
    right = bench.check_output("G(~avoid_bin) & F(go_to_flag)", item)
    assert right.valid_syntactic and right.valid_grounded and right.equivalent
    foreign = bench.check_output("F(go_to_flag) & G(~avoid_trash)", item)
    assert foreign.valid_syntactic and not foreign.valid_grounded and not foreign.equivalent
    assert "avoid_trash" in foreign.error
    wrong = bench.check_output("F(go_to_flag) | G(~avoid_bin)", item)
    assert wrong.valid_syntactic and wrong.valid_grounded and not wrong.equivalent
    for text in ("F(go_to_flag) &", "", "F[0,3](go_to_flag)", "true", "at(1,2)"):
        bad = bench.check_output(text, item)
        assert not bad.valid_syntactic and not bad.valid_grounded and not bad.equivalent


def test_prompt_grammar_plus_rule_is_the_enforced_grammar():
    props = ["go_to_flag", "avoid_bin"]
    enforced = {x for x in bench.ltl_gbnf(tuple(props)).splitlines() if not x.startswith("#")}
    shown = bench.prompt_grammar().splitlines() + [bench.props_rule(props)]
    assert {x for x in shown if not x.startswith("#")} == enforced
    assert '"go_to_flag"' in bench.props_rule(props) and "go_to_flag" not in bench.prompt_grammar()


@dataclass
class EchoModel:
    """Answers with a fixed formula, records the prompts."""

    answer: str = " F(go_to_flag)"
    name: str = "echo"
    prompts: list = field(default_factory=list)

    def generate(self, prompt, *, grammar=None, max_tokens=128, stop=(), temperature=0.0,
                 seed=None):
        self.prompts.append((prompt, grammar))
        return Generation(self.answer, 100, 3, 0.01, grammar is not None)


def test_every_variant_lists_propositions_and_p_adds_the_grammar(items):
    item = next(i for i in items if len(i.props) == 2)
    shots = items[:3]
    model = EchoModel()
    for name in bench.PAPER_VARIANTS:
        bench.translate_item(model, item, bench.Variant.parse(name), shots, max_tokens=16)
    prompts = dict(zip(bench.PAPER_VARIANTS, model.prompts, strict=True))
    suffix = f"Propositions: {', '.join(sorted(item.props))}\n"
    for name, (prompt, grammar) in prompts.items():
        query_block = prompt[prompt.rindex("Natural language:"):]
        assert suffix in query_block, name
        assert prompt.count("Propositions: ") == 4  # 3 examples + the query
        assert ("Every formula follows this grammar" in prompt) == ("P" in name.split("+"))
        assert ("Grammar rule: " + bench.props_rule(sorted(item.props)) in query_block) == (
            "P" in name.split("+"))
        assert (grammar is not None) == ("C" in name.split("+"))
    # a fixed prefix: another query changes only the last block
    other = next(i for i in items[10:] if i.props != item.props)
    bench.translate_item(model, other, bench.Variant.parse("F+P+C"), shots, max_tokens=16)
    a, b = prompts["F+P+C"][0], model.prompts[-1][0]
    assert a[: a.rindex("Natural language:")] == b[: b.rindex("Natural language:")]


# -------------------------------------------------------------------------------------- splits


def test_template_disjoint_split_has_no_shared_template(items):
    for seed in (0, 1):
        split = bench.draw(items, "disjoint", 200, seed, 0)
        assert len(split.evaluated) == 200
        evaluated = [lifted_pair(i) for i in split.evaluated]
        pool = [lifted_pair(i) for i in split.pool]
        assert not {s for s, _ in evaluated} & {s for s, _ in pool}
        assert not {f for _, f in evaluated} & {f for _, f in pool}
        assert len(split.pool) > 1000
        grown = bench.draw(items, "disjoint", 250, seed, 0)
        assert [i.row for i in grown.evaluated[:200]] == [i.row for i in split.evaluated]


def test_random_split_is_stable_under_growing_n(items):
    small, big = bench.draw(items, "random", 200, 1, 0), bench.draw(items, "random", 500, 1, 0)
    assert [i.row for i in big.evaluated[:200]] == [i.row for i in small.evaluated]
    assert [i.row for i in big.shots] == [i.row for i in small.shots]
    assert len(small.shots) == bench.SHOT_POOL
    assert not {i.row for i in small.shots} & {i.row for i in big.evaluated}
    assert [i.row for i in bench.draw(items, "random", 200, 2, 0).evaluated] != [
        i.row for i in small.evaluated]


@needs_lbt
def test_baselines_copy_from_the_pool(items):
    split = bench.draw(items, "random", 50, 0, 0)
    retriever = bench.Retriever(split.pool)
    hits = 0
    for item in split.evaluated:
        output = bench.baseline_output(retriever, item, "lookup")
        query = lift(item.sentence, item.phrases)[0]
        assert (output == "") == (retriever.lookup(query) is None)
        hits += bench.check_output(output, item).equivalent
    assert hits >= 40  # the dataset's redundancy: most lifted sentences recur in the pool
    disjoint = bench.draw(items, "disjoint", 50, 0, 0)
    retriever = bench.Retriever(disjoint.pool)
    assert all(bench.baseline_output(retriever, i, "lookup") == "" for i in disjoint.evaluated)
    assert all(bench.baseline_output(retriever, i, "NN-copy") for i in disjoint.evaluated)


# ------------------------------------------------------------------------------- resumability


@needs_lbt
def test_rerun_skips_done_rows_and_survives_a_cut_line(items, tmp_path):
    store = bench.ResultStore(tmp_path / bench.ITEMS_CSV)
    calls = []

    def factory():
        calls.append(1)
        return EchoModel()

    cells = bench.plan("random", [bench.Variant.parse("F"), bench.Variant.parse("lookup")],
                       [5], 2)
    assert [(c.shots, c.rerun, c.variant.name) for c in cells] == [
        (5, 0, "F"), (5, 1, "F"), (0, 0, "lookup"), (0, 1, "lookup")]
    added = bench.run_cells(items, cells[:1], 3, store, model_factory=factory, progress=False)
    store.close()
    assert added == 3 and calls == [1]
    with (tmp_path / bench.ITEMS_CSV).open("a") as handle:
        handle.write("12,F,5,1,F(a),True")  # an interrupted write: no newline
    store = bench.ResultStore(tmp_path / bench.ITEMS_CSV)
    assert len(store.rows) == 3
    added = bench.run_cells(items, cells, 4, store, model_factory=factory, progress=False)
    store.close()
    assert added == 4 * 4 - 3 and calls == [1, 1]
    again = bench.ResultStore(tmp_path / bench.ITEMS_CSV)
    assert bench.run_cells(items, cells, 4, again, model_factory=None, progress=False) == 0
    again.close()
    rows = list(csv.DictReader((tmp_path / bench.ITEMS_CSV).open()))
    assert len(rows) == 16 and len({(r["variant"], r["rerun"], r["item_id"]) for r in rows}) == 16
    for column in ("item_id", "variant", "shots", "rerun", "output", "valid_syntactic",
                   "valid_grounded", "equivalent", "seconds"):
        assert column in rows[0]
    text = bench.write_summary(tmp_path)
    assert (tmp_path / bench.SUMMARY_MD).read_text() == text
    assert "| 5 | F | Gemma 3 27B | 56.80 ± 4.76 |" in text and "4 × 2" in text
    with pytest.raises(ValueError):
        bench.ResultStore(tmp_path / bench.ITEMS_CSV).append(bench.read_rows(
            tmp_path / bench.ITEMS_CSV)[0])


def test_summarize_command_regenerates_from_the_csv(tmp_path, capsys):
    store = bench.ResultStore(tmp_path / bench.ITEMS_CSV)
    for i in range(3):
        store.append(_row("F+P", 20, 0, i, i == 0))
    store.close()
    assert bench.main(["summarize", str(tmp_path)]) == 0
    out = capsys.readouterr().out
    assert "| 20 | F+P | Gemma 3 27B | 89.73 ± 2.37 |" in out and "| 3 × 1 |" in out
    assert (tmp_path / bench.SUMMARY_MD).read_text() + "\n" == out
    assert bench.main(["summarize", str(tmp_path / "nope")]) == 2


# ------------------------------------------------------------------------ equivalence checking


def test_pair_reduction_covers_every_pair():
    items = [
        _item(0, "F(a) & F(b)", ("a", "b")),
        _item(1, "F(b) & F(a)", ("b", "a")),
        _item(2, "F(c) & F(d)", ("c", "d")),
        _item(3, "F(a) | G(~c)", ("a", "c")),
        _item(4, "a U b", ("a", "b")),
        _item(5, "F(a) & F(b)", ("a", "b")),  # duplicate formula: counted once
    ]
    n_formulas, n_pairs, counts = bench.canonical_pairs(items)
    assert n_formulas == 5 and n_pairs == 10
    formulas = [eq.to_ltl(bench.ground_truth(i)) for i in items[:5]]
    brute = sum(eq.equivalent(x, y) for x, y in itertools.combinations(formulas, 2))
    assert sum(c for (a, b), c in counts.items() if eq.equivalent(a, b)) == brute == 1


@needs_lbt
def test_crosscheck_agrees_on_a_sample_of_dataset_pairs(items):
    # the full run (all 19,758 canonical pairs = all 20.7 M pairs) is
    # `scripts/bench_nl2ltl crosscheck`; CI checks a random sample
    report = bench.crosscheck(items, sample=250, seed=1, progress=False)
    assert report["distinct_formulas"] == 6440
    assert report["pairs"] == 6440 * 6439 // 2
    assert report["checked"] == 250
    assert report["disagreements"] == []


def _ap(i):
    return ("ap", f"p{i}")


# equivalent canonical pairs found among the dataset's ground truths by the full crosscheck
DATASET_EQUIVALENCES = [
    (("U", _ap(0), ("G", ("F", _ap(1)))), ("U", ("F", _ap(2)), ("G", ("F", _ap(1))))),
    (("U", _ap(0), ("G", ("F", _ap(1)))), ("|", ("G", ("F", _ap(1))), ("G", ("F", _ap(1))))),
    (("&", ("F", _ap(0)), ("F", _ap(0))), ("U", ("!", _ap(1)), ("F", _ap(0)))),
    (("U", ("G", ("!", _ap(0))), ("F", _ap(1))), ("U", ("!", _ap(2)), ("F", _ap(1)))),
    (("i", ("F", _ap(0)), _ap(1)), ("|", _ap(1), ("G", ("!", _ap(0))))),
    (("i", _ap(0), _ap(0)), ("i", ("F", _ap(1)), ("F", _ap(1)))),
]


@needs_lbt
@pytest.mark.parametrize(("phi", "psi"), DATASET_EQUIVALENCES)
def test_dataset_equivalences_found_by_both_procedures(phi, psi):
    assert eq.equivalent(phi, psi)
    assert eq.lasso_equivalent(phi, psi, max_len=3)


# ------------------------------------------------------------------------------ with the model


@pytest.mark.llm
def test_grammar_covers_every_ground_truth(items):
    pytest.importorskip("llama_cpp")
    from help_agent.llm import LanguageModelError, LlamaCppModel

    try:
        model = LlamaCppModel(n_ctx=256)
    except LanguageModelError as exc:
        pytest.skip(str(exc))
    report = bench.coverage(items, model)
    assert report["distinct_formulas"] == 6440
    assert report["parsed_pct"] == 100.0
    assert report["grammar_pct"] == 100.0
    assert report["failures"] == []


@pytest.mark.llm
@needs_lbt
def test_quick_benchmark_run_constrained_is_always_valid(tmp_path):
    pytest.importorskip("llama_cpp")
    code = bench.main(
        ["--variants", "F+C,F+P+C+L", "--shots", "5", "--n", "10", "--reruns", "1",
         "--max-tokens", "64", "--threads", "1", "--out", str(tmp_path), "--no-progress"]
    )
    assert code == 0
    rows = list(csv.DictReader((tmp_path / bench.ITEMS_CSV).open()))
    assert len(rows) == 20
    assert {r["variant"] for r in rows} == {"F+C", "F+P+C+L"}
    assert all(r["valid_syntactic"] == "True" and r["valid_grounded"] == "True" for r in rows)
    assert all(float(r["seconds"]) > 0 for r in rows)
    table = (tmp_path / bench.SUMMARY_MD).read_text()
    assert "| 5 | F+C | Gemma 3 27B | 49.40 ± 5.59 |" in table


def test_bad_arguments_are_readable(capsys):
    with pytest.raises(SystemExit):
        bench.main(["--variants", "F+Q"])
    assert "bad variant" in capsys.readouterr().err
    assert bench.main(["--data", "/nonexistent.jsonl"]) == 2
    assert "not found" in capsys.readouterr().err
