"""Reasoning backends: template (deterministic), LLM with a scripted model, and the real GGUF."""

from __future__ import annotations

import importlib.util
import re

import pytest

from help_agent import planning, reasoning
from help_agent.llm import Generation, LanguageModelError
from help_agent.reasoning import (
    ConflictInfo,
    LlmReasoner,
    RequestInfo,
    RobotProfile,
    TemplateReasoner,
    parse_capabilities,
)
from stl_planner import parser
from stl_planner.gridmap import GridMap, default_map_path

PICKER = RobotProfile("mobile_1", "mobile_picker", "can navigate; cannot lift pallets", (7, 3))
FORKLIFT = RobotProfile("forklift_1", "forklift", "can navigate; can lift pallets", (0, 9))
CONFLICT = ConflictInfo("c1", "A pallet blocks the aisle", "pallet", (7, 4), 0)


@pytest.fixture(scope="module")
def grid() -> GridMap:
    return GridMap.load(default_map_path())


@pytest.fixture(scope="module")
def site(grid):
    return planning.help_site(grid, CONFLICT.cell)


def request_from(need) -> RequestInfo:
    return RequestInfo("r1", PICKER.robot_id, need.description, CONFLICT.description,
                       CONFLICT.cell, need.required, PICKER.capabilities)


def test_parse_capabilities_reads_negations():
    assert parse_capabilities("can navigate; cannot lift pallets") == {"navigate": True,
                                                                       "lift": False}
    assert parse_capabilities("Can drive and can't lift") == {"navigate": True, "lift": False}
    assert parse_capabilities("forklift, able to carry loads") == {"lift": True, "carry": True}
    assert parse_capabilities("") == {}


def test_template_requester_needs_help_it_cannot_give_itself():
    need = TemplateReasoner().need_help(CONFLICT, PICKER)
    assert need.needed and need.required == ("lift pallets",) and need.location == (7, 4)
    assert "(7, 4)" in need.description and "cannot lift pallets" in need.description
    assert "mobile_1" in need.description and need.source == "template"
    assert not TemplateReasoner().need_help(CONFLICT, FORKLIFT).needed


def test_template_helper_matches_capabilities(site):
    request = request_from(TemplateReasoner().need_help(CONFLICT, PICKER))
    yes = TemplateReasoner().can_help(request, FORKLIFT, distance=12, site=site)
    assert yes.can_help and "lift pallets" in yes.uses
    assert "(0, 9)" in yes.offer_text and "12 steps" in yes.offer_text
    assert "drop_site (6, 1)" in yes.offer_text
    other_picker = RobotProfile("mobile_2", "mobile_picker", "can navigate; cannot lift", (0, 0))
    no = TemplateReasoner().can_help(request, other_picker, distance=5, site=site)
    assert not no.can_help and no.reason == "cannot lift pallets"
    stl = TemplateReasoner().help_stl(request, yes, FORKLIFT, site=site, regions=[])
    assert (stl.text, stl.source) == (site.canonical_stl, "template")


class ScriptedModel:
    """A fake LanguageModel that answers from a script and records the grammars it got."""

    name = "scripted"

    def __init__(self, answers):
        self.answers = list(answers)
        self.calls = []

    def generate(self, prompt, *, grammar=None, max_tokens=128, stop=(), temperature=0.0,
                 seed=None):
        self.calls.append((prompt, grammar))
        answer = self.answers.pop(0)
        if isinstance(answer, Exception):
            raise answer
        return Generation(answer, 100, 10, 0.01, grammar is not None)


def test_llm_backend_uses_grammars_and_logs_every_call(grid, site):
    logs = []
    model = ScriptedModel([
        " yes\nlocation: (7, 4)\nrequired: lift pallets\nreason: I cannot lift it.\n",
        " yes\nuses: lift pallets; navigate\noffer: I will move the pallet away.\n",
        " pnp(prop_1, prop_2)\n",                  # lifted: region names are placeholders
    ])
    llm = LlmReasoner(model, log=logs.append)
    need = llm.need_help(CONFLICT, PICKER)
    assert need.needed and need.source == "llm" and need.required == ("lift pallets",)
    assert need.reason == "I cannot lift it"
    answer = llm.can_help(request_from(need), FORKLIFT, distance=12, site=site)
    assert answer.can_help and answer.source == "llm"
    assert answer.uses == ("lift pallets", "navigate")
    assert answer.offer_text.startswith("I will move the pallet away.")
    assert "help_site (7, 4)" in answer.offer_text          # facts are always stated
    stl = llm.help_stl(request_from(need), answer, FORKLIFT, site=site,
                       regions=sorted(grid.regions))
    assert (stl.text, stl.source) == ("pnp(help_site, drop_site)", "llm")
    grammars = [g for _, g in model.calls]
    assert all(grammars)
    assert "location: (7, 4)" in grammars[0]
    # the STL prompt and grammar are lifted: no map or site names, the names come back after
    assert "prop_1" in grammars[2] and "help_site" not in grammars[2]
    stl_prompt = model.calls[2][0]
    assert stl_prompt.startswith(reasoning.stl_prefix())
    # it translates the model's own words and the site, not the robot-specific facts
    assert "help_site" not in stl_prompt
    assert stl_prompt.endswith("I will move the pallet away. The object stands at prop_1 and "
                               "prop_2 is free.\nSTL:")
    assert FORKLIFT.robot_id not in stl_prompt and "12 steps" not in stl_prompt
    assert [r["step"] for r in logs] == ["need_help", "can_help", "offer_to_stl"]
    assert all("prompt" in r and "seconds" in r for r in logs)


def test_robots_of_one_kind_ask_the_same_can_help_question_wherever_they_stand(site):
    """The shared model's memo can answer them once: the question names no robot position."""
    request = RequestInfo("r1", "mobile_1", "mobile_1 needs a pallet lifted",
                          "a pallet blocks the aisle", (7, 4), ("lift pallets",))
    near = reasoning.RobotProfile("forklift_1", "forklift", FORKLIFT.capabilities, (1, 1))
    far = reasoning.RobotProfile("forklift_2", "forklift", FORKLIFT.capabilities, (18, 9))
    picker = reasoning.RobotProfile("mobile_2", "mobile_picker", PICKER.capabilities, (1, 1))
    assert reasoning.can_help_suffix(request, near) == reasoning.can_help_suffix(request, far)
    assert reasoning.can_help_suffix(request, near) != reasoning.can_help_suffix(request, picker)
    said = reasoning.HelpAnswer(True, ("lift pallets",), "forklift_1 at (1, 1) ...", "", "llm",
                                words="I will lift the pallet out of the aisle.")
    other = reasoning.HelpAnswer(True, ("lift pallets",), "forklift_2 at (18, 9) ...", "", "llm",
                                 words="I will lift the pallet out of the aisle.")
    assert reasoning.stl_query(said, site) == reasoning.stl_query(other, site)


def test_llm_backend_is_overruled_when_it_contradicts_declared_capabilities(site):
    logs = []
    model = ScriptedModel([
        " no\nreason: I am fine.\n",                               # picker says no help needed
        " yes\nuses: lift pallets\noffer: I can lift it.\n",       # non-lifter offers lifting
    ])
    llm = LlmReasoner(model, log=logs.append)
    need = llm.need_help(CONFLICT, PICKER)
    assert need.needed and need.source == "llm-overruled"
    other_picker = RobotProfile("mobile_2", "mobile_picker", "can navigate; cannot lift", (0, 0))
    answer = llm.can_help(request_from(need), other_picker, distance=3, site=site)
    assert not answer.can_help and answer.source == "llm-overruled"
    assert [r["event"] for r in logs].count("llm_overruled") == 2


def test_llm_backend_falls_back_when_the_model_fails(grid, site):
    model = ScriptedModel([LanguageModelError("boom"), "garbage", " F(nowhere\n"])
    llm = LlmReasoner(model)
    assert llm.need_help(CONFLICT, PICKER).source == "template-fallback"
    request = request_from(TemplateReasoner().need_help(CONFLICT, PICKER))
    assert llm.can_help(request, FORKLIFT, distance=12, site=site).source == "template-fallback"
    answer = TemplateReasoner().can_help(request, FORKLIFT, distance=12, site=site)
    stl = llm.help_stl(request, answer, FORKLIFT, site=site, regions=sorted(grid.regions))
    assert stl.text == site.canonical_stl and stl.source == "template" and stl.error


def test_make_reasoner_rejects_unknown_backends():
    with pytest.raises(ValueError, match="expected one of template, llm, llm-local"):
        reasoning.make_reasoner("gpt")


def test_prompts_are_a_fixed_prefix_and_a_short_suffix(grid, site):
    """Every prompt kind starts with one constant prefix; only the suffix depends on the call."""
    other = RobotProfile("forklift_2", "forklift", "can navigate; can lift pallets", (14, 1))
    conflict2 = ConflictInfo("c2", "A box blocks the aisle", "box", (3, 2), 0)
    need_prompts = [reasoning.need_help_prompt(c, me) for c, me in
                    ((CONFLICT, PICKER), (conflict2, PICKER))]
    assert all(p.startswith(reasoning.need_help_prefix()) for p in need_prompts)
    request = request_from(TemplateReasoner().need_help(CONFLICT, PICKER))
    can = [reasoning.can_help_prompt(request, me) for me in (FORKLIFT, other)]
    assert all(p.startswith(reasoning.can_help_prefix()) for p in can)
    for prompt, prefix in ((need_prompts[0], reasoning.need_help_prefix()),
                           (can[0], reasoning.can_help_prefix())):
        assert len(prompt) - len(prefix) < 0.4 * len(prefix)
    # the STL prefix names no region at all, so it is the same on every map
    assert not any(name in reasoning.stl_prefix() for name in grid.regions)
    assert "help_site" not in reasoning.stl_prefix()


def test_a_shared_model_gets_the_prefixes_registered(site):
    class Registering(ScriptedModel):
        def __init__(self, answers):
            super().__init__(answers)
            self.prefixes = []

        def register_prefix(self, prefix):
            self.prefixes.append(prefix)

    model = Registering([" no\nreason: I can lift it.\n"])
    LlmReasoner(model)
    assert model.prefixes == [reasoning.need_help_prefix(), reasoning.can_help_prefix(),
                              reasoning.stl_prefix()]


@pytest.mark.llm
@pytest.mark.skipif(importlib.util.find_spec("llama_cpp") is None,
                    reason="llama-cpp-python is not installed (scripts/setup.sh installs it)")
def test_real_gguf_outputs_are_grammar_valid(grid, site):
    """The default Gemma 3 270M base model through the llm backend: every output parses."""
    from help_agent.llm import LlamaCppModel

    logs = []
    llm = reasoning.make_reasoner("llm-local", log=logs.append)
    assert isinstance(llm.model, LlamaCppModel) and llm.backend == "llm-local"
    need = llm.need_help(CONFLICT, PICKER)
    answer = llm.can_help(request_from(need), FORKLIFT, distance=12, site=site)
    stl = llm.help_stl(request_from(need), answer, FORKLIFT, site=site,
                       regions=sorted(grid.regions))
    by_step = {r["step"]: r for r in logs if r.get("event") == "llm"}
    assert set(by_step) == {"need_help", "can_help", "offer_to_stl"}
    assert all(r["constrained"] for r in by_step.values())
    need_raw = by_step["need_help"]["response"]
    assert re.fullmatch(r" (yes\nlocation: \(7, 4\)\nrequired: [a-z ;]+\nreason: [^\n]+"
                        r"|no\nreason: [^\n]+)\n", need_raw), need_raw
    can_raw = by_step["can_help"]["response"]
    assert re.fullmatch(r" (yes\nuses: [a-z ;]+\noffer: [^\n]+|no\nreason: [^\n]+)\n",
                        can_raw), can_raw
    translation = by_step["offer_to_stl"]
    if translation["completion_tokens"] < reasoning.STL_MAX_TOKENS:   # not cut: must parse
        assert translation["valid"], translation
        allowed = sorted(grid.regions) + ["help_site", "drop_site"]
        parser.parse(translation["stl"], regions=allowed)
        assert stl.source == "llm" and stl.text == translation["stl"]
    else:                                           # cut: the canonical task is used instead
        assert stl.source == "template" and stl.text == site.canonical_stl
    # what the robot acts on is consistent with its declared capabilities either way
    assert need.needed and answer.can_help
