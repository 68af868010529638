"""The NL->LTL benchmark: variants, summary, pair reduction, crosscheck, coverage, a quick run."""

from __future__ import annotations

import csv
import itertools
import shutil

import pytest

from warehouse_experiments.exp1 import benchmark as bench
from warehouse_experiments.exp1 import ltl_equivalence as eq
from warehouse_experiments.exp1.dataset import NaviItem, load_navi

needs_lbt = pytest.mark.skipif(shutil.which("lbt") is None, reason="lbt is not installed")


@pytest.fixture(scope="module")
def items():
    return load_navi()


def test_variant_names_round_trip():
    for name in bench.ALL_VARIANTS:
        assert bench.Variant.parse(name).name == name
    assert bench.Variant.parse("f+c+p").name == "F+P+C"
    for bad in ("", "P+C", "F+X", "F+C+C"):
        with pytest.raises(ValueError):
            bench.Variant.parse(bad)


def _result(variant, shots, rerun, valid, accurate, repaired=False):
    return bench.ItemResult(rerun, variant, shots, 0, 0, "s", "a", "a", valid, accurate, "", 0.5,
                            10, 3, repaired)


def test_summary_means_and_stds_over_reruns():
    results = [
        _result("F+C", 5, 0, True, True),
        _result("F+C", 5, 0, True, False, repaired=True),
        _result("F+C", 5, 1, True, True),
        _result("F+C", 5, 1, True, True),
        _result("F", 5, 0, False, False),
        _result("F", 5, 0, True, True),
    ]
    cells = bench.summarize(results)
    assert [c.variant for c in cells] == ["F", "F+C"]
    f_c = cells[1]
    assert f_c.validity == (100.0, 0.0) and f_c.runs == 2 and f_c.repaired == 1
    assert f_c.accuracy[0] == pytest.approx(75.0)
    assert f_c.accuracy[1] == pytest.approx(35.355, abs=1e-2)
    table = bench.markdown_table(cells, model_name="m.gguf", command="cmd")
    assert "| F+C | 5 | 100.0 ± 0.0 | 75.0 ± 35.4 |" in table
    assert "| F | 5 | 50.0 | 50.0 |" in table  # one run: no std
    assert "57-77" in table and "64-93" in table


def _item(row, ltl, props):
    return NaviItem(row=row, source_id=row, sentence=f"s{row}", ltl=ltl, props=props, phrases=())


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
    # the canonical pairs decide exactly what the original pairs decide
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
        ["--variants", "F+C,F+P+C+L", "--shots", "5", "--n", "20", "--reruns", "1",
         "--max-tokens", "64", "--threads", "1", "--out", str(tmp_path), "--no-progress"]
    )
    assert code == 0
    (csv_path,) = tmp_path.glob("nl2ltl_items_*.csv")
    (md_path,) = tmp_path.glob("nl2ltl_summary_*.md")
    rows = list(csv.DictReader(csv_path.open()))
    assert len(rows) == 40
    assert {r["variant"] for r in rows} == {"F+C", "F+P+C+L"}
    assert all(r["valid"] == "True" for r in rows)
    assert all(float(r["seconds"]) > 0 for r in rows)
    table = md_path.read_text()
    assert "| F+C | 5 | 100.0 |" in table and "| F+P+C+L | 5 | 100.0 |" in table


def test_bad_arguments_are_readable(capsys):
    with pytest.raises(SystemExit):
        bench.main(["--variants", "F+Q"])
    assert "bad variant" in capsys.readouterr().err
    assert bench.main(["--data", "/nonexistent.jsonl"]) == 2
    assert "not found" in capsys.readouterr().err
