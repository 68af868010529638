"""nl2tl: prompt building, the answer grammar wrapper, translation and lifting (scripted model)."""

from __future__ import annotations

from dataclasses import dataclass, field

import pytest

from help_agent import nl2tl
from help_agent.llm import Generation, LanguageModel, LanguageModelError
from stl_planner.formula import Atom, Eventually, Until
from stl_planner.grammar import gbnf
from stl_planner.parser import parse

EXAMPLES = [
    ("always avoid the tree", "G(~avoid_tree)"),
    ("go to the house", "F(go_to_house)"),
]


@dataclass
class ScriptedModel:
    """Answers from a list and records what it was asked."""

    answers: list[str]
    name: str = "scripted"
    calls: list[dict] = field(default_factory=list)
    fail: bool = False

    def generate(self, prompt, *, grammar=None, max_tokens=128, stop=(), temperature=0.0,
                 seed=None):
        self.calls.append({"prompt": prompt, "grammar": grammar, "max_tokens": max_tokens,
                           "stop": tuple(stop)})
        if self.fail:
            raise LanguageModelError("model exploded")
        text = self.answers.pop(0)
        tokens = max_tokens if text.endswith("...") else len(text.split())
        return Generation(text.removesuffix("..."), 100, tokens, 0.01, grammar is not None)


def test_scripted_model_satisfies_the_protocol():
    assert isinstance(ScriptedModel([]), LanguageModel)


def test_prompt_is_completion_style_with_shared_prefix():
    prompt = nl2tl.build_prompt(" walk  to\nthe tree ", EXAMPLES, grammar_in_prompt="root ::= x")
    assert prompt.startswith(nl2tl.DEFAULT_INSTRUCTION)
    assert "Every formula follows this grammar (GBNF):\nroot ::= x\n\n" in prompt
    assert "Natural language: go to the house\nLTL: F(go_to_house)\n\n" in prompt
    assert prompt.endswith("Natural language: walk to the tree\nLTL:")
    other = nl2tl.build_prompt("something else", EXAMPLES, grammar_in_prompt="root ::= x")
    shared = prompt[: prompt.index("Natural language: walk")]
    assert other.startswith(shared)  # examples before the query: the KV cache is reused
    stl = nl2tl.build_prompt("q", [], instruction="", label="STL")
    assert stl == "Natural language: q\nSTL:"


def test_answer_grammar_renames_root_only_as_a_rule():
    inner = 'root ::= ws x ws\nx ::= "root" | [r] "oot" | roots\nroots ::= "a" # root comment\n'
    wrapped = nl2tl.answer_gbnf(inner)
    first, *rest = wrapped.splitlines()
    assert first == 'root ::= " "? nl2tl-answer-formula "\\n"*'
    body = "\n".join(rest)
    assert "nl2tl-answer-formula ::= ws x ws" in body
    assert '"root"' in body and "roots ::=" in body and "# root comment" in body
    with pytest.raises(ValueError):
        nl2tl.answer_gbnf('start ::= "a"')


def test_translate_parses_and_checks_regions():
    model = ScriptedModel([" F(go_to_house) U avoid_tree", " F(go_to_barn)", "F(go_to_house) &"])
    regions = ["go_to_house", "avoid_tree"]
    ok = nl2tl.translate(model, "q", EXAMPLES, gbnf=None, grammar_in_prompt=None, regions=regions)
    assert ok.valid and ok.error == ""
    assert ok.formula == Until(Eventually(Atom("go_to_house")), Atom("avoid_tree"))
    assert ok.text == "F(go_to_house) U avoid_tree" and not ok.constrained
    unknown = nl2tl.translate(model, "q", EXAMPLES, gbnf=None, grammar_in_prompt=None,
                              regions=regions)
    assert not unknown.valid and unknown.error.startswith("UnknownRegionError")
    broken = nl2tl.translate(model, "q", EXAMPLES, gbnf=None, grammar_in_prompt=None,
                             regions=regions)
    assert not broken.valid and broken.error.startswith("STLSyntaxError")
    assert "\n" not in broken.error
    assert all(call["stop"] == ("\n",) and call["grammar"] is None for call in model.calls)


def test_constrained_translation_passes_the_wrapped_grammar():
    grammar = gbnf(regions=["a", "b"], intervals=False, allow_at=False, allow_pnp=False)
    model = ScriptedModel([" F(a) & b"])
    result = nl2tl.translate(model, "q", [], gbnf=grammar, grammar_in_prompt=None, regions=["a"])
    assert model.calls[0]["grammar"] == nl2tl.answer_gbnf(grammar)
    assert result.constrained
    assert not result.valid  # b is not an allowed region here: parsing still decides


def test_cut_constrained_answer_is_completed_but_free_answer_is_not():
    grammar = gbnf(regions=["a", "b"], intervals=False, allow_at=False, allow_pnp=False)
    looping = " F(a) | F(a) | F(a) | F(..."
    model = ScriptedModel([looping, looping, " G(F(G(F(..."])
    cut = nl2tl.translate(model, "q", [], gbnf=grammar, grammar_in_prompt=None, regions=["a", "b"],
                          max_tokens=12)
    assert cut.valid and cut.repaired
    assert cut.text == "F(a) | F(a) | F(a) | F(a)" and "max_tokens=12" in cut.error
    free = nl2tl.translate(model, "q", [], gbnf=None, grammar_in_prompt=None, regions=["a", "b"],
                           max_tokens=12)
    assert not free.valid and not free.repaired
    nested = nl2tl.translate(model, "q", [], gbnf=grammar, grammar_in_prompt=None,
                             regions=["a", "b"], max_tokens=12)
    assert nested.valid and parse(nested.text) == parse("G(F(G(F(a))))")


def test_complete_cut_answer_edge_cases():
    assert nl2tl.complete_cut_answer("G(~a U b_", ["a", "b_c"]) == "G(~a U b_c)"
    assert nl2tl.complete_cut_answer("~~~", ["a"]) == "~~~a"
    assert nl2tl.complete_cut_answer("F(a) &", ["a", "b"]) == "F(a) & a"
    assert nl2tl.complete_cut_answer("(((", None) is None


def test_model_failure_is_reported_not_raised():
    model = ScriptedModel([], fail=True)
    result = nl2tl.translate(model, "q", [], gbnf=None, grammar_in_prompt=None, regions=None)
    assert not result.valid and "model exploded" in result.error


def test_lifted_translation_hides_phrases_and_restores_names():
    grammar_calls = []

    def grammar_for(names):
        grammar_calls.append(list(names))
        return gbnf(regions=names, intervals=False, allow_at=False, allow_pnp=False)

    model = ScriptedModel([" prop_2 U F(prop_1)"])
    phrases = [("go to the house", "go_to_house"), ("hold the flag", "hold_flag")]
    lifted_examples = [("prop_1 until prop_2", "prop_1 U prop_2")]
    result = nl2tl.translate_lifted(
        model,
        "hold the flag until you go to the house",
        phrases,
        lifted_examples,
        grammar_for=grammar_for,
        grammar_in_prompt=None,
    )
    prompt = model.calls[0]["prompt"]
    assert prompt.endswith("Natural language: prop_1 until you prop_2\nLTL:")
    assert "hold the flag" not in prompt
    assert grammar_calls == [["prop_1", "prop_2"]]
    assert result.lifted and result.valid
    assert result.text == "go_to_house U F(hold_flag)"
    assert result.formula == parse("go_to_house U F(hold_flag)")


def test_lifted_translation_without_phrase_matches_translates_plainly():
    model = ScriptedModel([" F(go_to_house)"])
    result = nl2tl.translate_lifted(
        model, "walk around", [("go to the house", "go_to_house")], [], grammar_for=None,
        grammar_in_prompt=None,
    )
    assert result.valid and result.text == "F(go_to_house)"
    assert model.calls[0]["prompt"].endswith("walk around\nLTL:")


def test_propositions_and_grammar_rule_per_block_keep_a_fixed_prefix():
    examples = [("go to the house", "F(go_to_house)", ["go_to_house"])]

    def rule(props):
        return "region ::= " + " | ".join(f'"{p}"' for p in props)

    prompt = nl2tl.build_prompt("avoid the tree", examples, grammar_in_prompt="root ::= region",
                                query_props=["avoid_tree"], props_rule=rule)
    assert ("Natural language: go to the house\nPropositions: go_to_house\n"
            'Grammar rule: region ::= "go_to_house"\nLTL: F(go_to_house)\n\n') in prompt
    assert prompt.endswith('Natural language: avoid the tree\nPropositions: avoid_tree\n'
                           'Grammar rule: region ::= "avoid_tree"\nLTL:')
    prefix = nl2tl.prompt_prefix(examples, grammar_in_prompt="root ::= region", with_props=True,
                                 props_rule=rule)
    assert prompt.startswith(prefix)
    assert prompt[len(prefix):] == nl2tl.prompt_suffix("avoid the tree", props=["avoid_tree"],
                                                       props_rule=rule)
    listed = nl2tl.build_prompt("q", examples, query_props=["a"])
    assert "Grammar rule" not in listed and listed.endswith("Propositions: a\nLTL:")
    with pytest.raises(ValueError):
        nl2tl.build_prompt("q", EXAMPLES, query_props=["a"])  # examples without propositions
    model = ScriptedModel([" F(a)"])
    nl2tl.translate(model, "q", examples, gbnf=None, grammar_in_prompt=None, regions=None,
                    query_props=["a"])
    assert model.calls[0]["prompt"].endswith("Natural language: q\nPropositions: a\nLTL:")


def test_lifted_translation_lists_the_placeholders():
    model = ScriptedModel([" prop_1 U prop_2"])
    result = nl2tl.translate_lifted(
        model, "hold the flag until you go to the house",
        [("go to the house", "go_to_house"), ("hold the flag", "hold_flag")],
        [("prop_1 until prop_2", "prop_1 U prop_2", ["prop_1", "prop_2"])],
        grammar_for=None, grammar_in_prompt=None, list_props=True,
    )
    prompt = model.calls[0]["prompt"]
    assert "Propositions: prop_1, prop_2\nLTL: prop_1 U prop_2" in prompt
    assert prompt.endswith("prop_1 until you prop_2\nPropositions: prop_1, prop_2\nLTL:")
    assert result.text == "hold_flag U go_to_house" and result.valid
