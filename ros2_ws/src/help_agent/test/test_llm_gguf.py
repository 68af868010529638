"""llm.py over the real Gemma 3 270M GGUF: constrained generation, grammar checks, errors."""

from __future__ import annotations

import builtins
import logging

import pytest

from help_agent import llm, nl2tl
from stl_planner.grammar import gbnf
from stl_planner.parser import parse

pytestmark = pytest.mark.llm
pytest.importorskip("llama_cpp")


@pytest.fixture(scope="module")
def model():
    try:
        path = llm.default_model_path()
    except llm.LanguageModelError as exc:
        pytest.skip(str(exc))
    return llm.LlamaCppModel(path, n_ctx=1024)


GRAMMAR = gbnf(regions=["go_to_house", "pick_apple"], intervals=False, allow_at=False,
               allow_pnp=False)
PROMPT = (
    "Natural language: always eventually go to house\nLTL: G(F(go_to_house))\n\n"
    "Natural language: pick apple until you go to house\nLTL:"
)


def test_model_satisfies_protocol(model):
    assert isinstance(model, llm.LanguageModel)
    assert model.name.endswith(".gguf")


def test_constrained_generation_parses(model, caplog):
    with caplog.at_level(logging.DEBUG, logger="help_agent.llm"):
        out = model.generate(PROMPT, grammar=nl2tl.answer_gbnf(GRAMMAR), max_tokens=48,
                             stop=["\n"])
    assert out.constrained and out.completion_tokens > 0 and out.seconds > 0
    assert out.prompt_tokens > 20
    formula = parse(out.text, regions=["go_to_house", "pick_apple"])
    assert formula is not None
    assert any("response" in r.getMessage() and PROMPT in r.getMessage() for r in caplog.records)


def test_greedy_generation_is_deterministic_and_reuses_the_prefix(model):
    first = model.generate(PROMPT, max_tokens=12, stop=["\n"])
    second = model.generate(PROMPT, max_tokens=12, stop=["\n"])
    assert first.text == second.text and not first.constrained
    # one Llama instance is kept: its KV cache holds the last prompt and answer
    assert model._llama.n_tokens >= first.prompt_tokens


@pytest.mark.parametrize("prompt", [PROMPT, "Natural language: never go to house\nLTL:"])
def test_greedy_fast_path_equals_masking_the_whole_vocabulary(model, prompt):
    """generate() at temperature 0 checks the best tokens against the grammar first; it must
    answer exactly what llama-cpp-python's grammar sampler (whole vocabulary masked) does."""
    grammar = nl2tl.answer_gbnf(GRAMMAR)
    fast = model.generate(prompt, grammar=grammar, max_tokens=32, stop=["\n"])
    with model._lock:
        reference, _cut = model._sample_locked(prompt, model._grammar(grammar), 32, ["\n"],
                                               0.0, 0)
    assert fast.text == reference["choices"][0]["text"]
    assert fast.completion_tokens == reference["usage"]["completion_tokens"]


def test_grammar_acceptance_uses_llama_cpp_engine(model):
    assert model.grammar_accepts(GRAMMAR, "F(go_to_house) U pick_apple")
    assert model.grammar_accepts(GRAMMAR, "G(~pick_apple) -> F(go_to_house)")
    assert not model.grammar_accepts(GRAMMAR, "F(go_to_barn)")
    assert not model.grammar_accepts(GRAMMAR, "F(go_to_house) &")


def test_bad_grammar_is_a_readable_error_not_a_crash(model):
    with pytest.raises(llm.LanguageModelError, match="Undefined rule"):
        model.generate("Hello", grammar="root ::= missing", max_tokens=2)
    with pytest.raises(llm.LanguageModelError, match="invalid GBNF"):
        model.generate("Hello", grammar='start ::= "a"', max_tokens=2)
    # the model still works afterwards
    assert model.generate("Hello", grammar='root ::= "yes" | "no"', max_tokens=3).text in (
        "yes",
        "no",
    )


def test_bad_requests_are_readable_errors(model):
    with pytest.raises(llm.LanguageModelError, match="empty prompt"):
        model.generate("")
    with pytest.raises(llm.LanguageModelError, match="context window"):
        model.generate("word " * 2000, max_tokens=4)


def test_missing_model_file():
    with pytest.raises(llm.LanguageModelError, match="model file not found"):
        llm.LlamaCppModel("/nonexistent/model.gguf")


def test_missing_llama_cpp_says_how_to_install(monkeypatch):
    real_import = builtins.__import__

    def fake_import(name, *args, **kwargs):
        if name == "llama_cpp":
            raise ImportError("No module named 'llama_cpp'")
        return real_import(name, *args, **kwargs)

    monkeypatch.setattr(builtins, "__import__", fake_import)
    with pytest.raises(llm.LanguageModelError, match="pip install"):
        llm.LlamaCppModel("/nonexistent/model.gguf")
