"""NL reasoning of a robot about help: need help?, can I help?, and my offer as STL.

One interface (``Reasoner``), two backends chosen by the ``llm_backend`` parameter:

* ``template``: deterministic, no model. Capabilities are matched by keywords, request and offer
  texts come from templates and the help task is the canonical STL of the conflict
  (``pnp(help_site, drop_site)``, see ``planning.canonical_help_task``). Fast trials and tests.
* ``llm``: few-shot completion prompts to the fleet's shared model, served by ``llm_node``
  (``help_agent.llm.ServiceLanguageModel``); ``llm-local``: the same prompts to a model loaded
  in the robot's own process (``LlamaCppModel``, default Gemma 3 270M GGUF). Every output
  the robot acts on is decoded under a GBNF grammar: the need-help decision with the request
  fields (the location is forced to x_c and the required capabilities come from a closed
  vocabulary, so both are always present), the can-help decision with the offer fields, and the
  offer->STL translation through ``nl2tl.translate_lifted``: region names become placeholders
  (``prop_1``, ...), the grammar is ``stl_planner.grammar.gbnf`` over those placeholders, and the
  names are restored afterwards, so neither the prompt nor the grammar depends on the map.

Every prompt is a FIXED prefix (instruction and few-shot examples; ``*_prefix()``) plus a short
per-call suffix (``*_suffix()``): the shared model keeps the KV state of each prefix, so a call
evaluates only its suffix.

Decisions are additionally guarded by the keyword capability check: a robot never offers a
capability its own description denies, whatever the model says (logged as ``overruled``). The
*meaning* of an LLM help task is validated after planning (``planning.validate_help_path``); the
node falls back to the canonical STL when it does not resolve the conflict.

Every model call is reported through ``log`` as a structured record with prompt, response and
timings.
"""

from __future__ import annotations

import re
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any, Protocol

from help_common.capabilities import CAPABILITY_PHRASES, ability_of, parse_capabilities

Cell = tuple[int, int]
LogFn = Callable[[dict], None]

BACKENDS = ("template", "llm", "llm-local")



def _norm(text: str) -> str:
    return " ".join(text.lower().split())


def required_abilities(object_type: str, description: str) -> list[str]:
    """Abilities needed to clear a conflict (lifting for anything that stands in the way)."""
    text = _norm(f"{object_type} {description}")
    if any(w in text for w in ("person", "human", "worker")):
        return []                                     # wait, do not touch
    return ["lift"]                                   # pallets, boxes, unknown objects


def cell_text(cell: Cell) -> str:
    return f"({int(cell[0])}, {int(cell[1])})"


# --------------------------------------------------------------------------- data


@dataclass(frozen=True)
class RobotProfile:
    """What a robot knows about itself when it reasons."""

    robot_id: str
    robot_type: str
    capabilities: str
    cell: Cell


@dataclass(frozen=True)
class ConflictInfo:
    """A conflict report from the robot's detector."""

    conflict_id: str
    description: str
    object_type: str
    cell: Cell
    duration: int = 0


@dataclass(frozen=True)
class RequestInfo:
    """A help request as a helper sees it."""

    request_id: str
    requester_id: str
    description: str
    conflict_description: str
    conflict_cell: Cell
    required_capabilities: tuple[str, ...]
    requester_capabilities: str = ""


@dataclass(frozen=True)
class NeedHelp:
    """The requester's decision and the fields of its request."""

    needed: bool
    location: Cell
    required: tuple[str, ...]
    description: str
    reason: str
    source: str                      # "template", "llm", "llm-overruled"


@dataclass(frozen=True)
class HelpAnswer:
    """A helper's decision and the fields of its offer (or its decline reason)."""

    can_help: bool
    uses: tuple[str, ...]
    offer_text: str
    reason: str
    source: str
    #: the model's own offer sentence, without the facts appended for the requester; it, not
    #: the robot-specific ``offer_text``, is what the offer->STL step translates
    words: str = ""


@dataclass(frozen=True)
class HelpStl:
    """The STL help task a helper will plan for."""

    text: str
    source: str                      # "template" or "llm"
    error: str = ""                  # why the LLM answer was not usable ("" when it was)


@dataclass(frozen=True)
class HelpSite:
    """Where the help happens: region names and cells used by the STL task."""

    help_region: str
    help_cell: Cell
    drop_region: str
    drop_cell: Cell
    canonical_stl: str
    requester_cell: Cell | None = None


class Reasoner(Protocol):
    """The robot's reasoning backend."""

    backend: str

    def need_help(self, conflict: ConflictInfo, me: RobotProfile) -> NeedHelp: ...

    def can_help(self, request: RequestInfo, me: RobotProfile, *, distance: int | None,
                 site: HelpSite) -> HelpAnswer: ...

    def help_stl(self, request: RequestInfo, answer: HelpAnswer, me: RobotProfile, *,
                 site: HelpSite, regions: Sequence[str]) -> HelpStl: ...


# --------------------------------------------------------------------------- template backend


def _denied_clause(me: RobotProfile, required: Sequence[str]) -> str:
    abilities = parse_capabilities(me.capabilities)
    missing = [CAPABILITY_PHRASES[a] for a in required if not abilities.get(a, False)]
    return "I cannot " + " or ".join(missing) if missing else "I am blocked"


def _check_need(conflict: ConflictInfo, me: RobotProfile) -> tuple[bool, list[str], str]:
    required = required_abilities(conflict.object_type, conflict.description)
    abilities = parse_capabilities(me.capabilities)
    missing = [a for a in required if not abilities.get(a, False)]
    if not required:
        return False, [], "the conflict clears by waiting"
    if not missing:
        return False, required, "I can " + " and ".join(CAPABILITY_PHRASES[a] for a in required)
    return True, required, _denied_clause(me, required)


def _check_can(request: RequestInfo, me: RobotProfile) -> tuple[bool, list[str], str]:
    abilities = parse_capabilities(me.capabilities)
    required = [a for a in (ability_of(p) for p in request.required_capabilities) if a]
    if not required:
        required = required_abilities("", request.conflict_description)
    missing = [a for a in required if not abilities.get(a, False)]
    if missing:
        return False, [], "cannot " + " or ".join(CAPABILITY_PHRASES[a] for a in missing)
    uses = list(dict.fromkeys(required + (["navigate"] if abilities.get("navigate") else [])))
    return True, uses, ""


def request_text(conflict: ConflictInfo, me: RobotProfile, required: Sequence[str],
                 reason: str) -> str:
    """The NL request: scene, location, what is required and why the requester cannot."""
    what = " and ".join(CAPABILITY_PHRASES.get(a, a) for a in required) or "assistance"
    scene = conflict.description.strip().rstrip(".") or f"a {conflict.object_type or 'object'}"
    return (f"{me.robot_id} ({me.robot_type}) is blocked at {cell_text(me.cell)}: {scene} at "
            f"{cell_text(conflict.cell)}. Required: a robot that can {what}. "
            f"I cannot do it myself: {reason}.")


def offer_text(request: RequestInfo, me: RobotProfile, uses: Sequence[str],
               distance: int | None, site: HelpSite) -> str:
    """The NL offer: capabilities used, location and what the helper will do."""
    away = f", {distance} steps away" if distance is not None else ""
    abilities = " and ".join(CAPABILITY_PHRASES.get(a, a) for a in uses)
    return (f"{me.robot_id} ({me.robot_type}) at {cell_text(me.cell)}{away}, can {abilities}: "
            f"I will pick up the pallet at {site.help_region} {cell_text(site.help_cell)} and "
            f"place it at {site.drop_region} {cell_text(site.drop_cell)}.")


class TemplateReasoner:
    """Deterministic reasoning without a model."""

    backend = "template"

    def need_help(self, conflict: ConflictInfo, me: RobotProfile) -> NeedHelp:
        needed, required, reason = _check_need(conflict, me)
        text = request_text(conflict, me, required, reason) if needed else ""
        return NeedHelp(needed, conflict.cell,
                        tuple(CAPABILITY_PHRASES[a] for a in required), text, reason,
                        "template")

    def can_help(self, request: RequestInfo, me: RobotProfile, *, distance: int | None,
                 site: HelpSite) -> HelpAnswer:
        ok, uses, reason = _check_can(request, me)
        if not ok:
            return HelpAnswer(False, (), "", reason, "template")
        return HelpAnswer(True, tuple(CAPABILITY_PHRASES[a] for a in uses),
                          offer_text(request, me, uses, distance, site), "", "template")

    def help_stl(self, request: RequestInfo, answer: HelpAnswer, me: RobotProfile, *,
                 site: HelpSite, regions: Sequence[str]) -> HelpStl:
        return HelpStl(site.canonical_stl, "template")


# --------------------------------------------------------------------------- LLM backend

#: Free text of an answer: short, because every generated token costs a forward pass of the
#: shared model while other robots wait in its queue (the offer's facts are added afterwards).
_TEXT_RULE = 'text ::= [A-Za-z0-9 ,;:()\'_-]{2,60} "."?'
_CAPS_RULES = (
    'caps ::= cap ("; " cap){0,3}\n'
    "cap ::= " + " | ".join(f'"{p}"' for p in CAPABILITY_PHRASES.values())
)

NEED_INSTRUCTION = (
    "Warehouse robots decide whether they need help with a conflict that blocks their path. "
    "A robot needs help when the conflict requires a capability it does not have.\n\n"
)
NEED_EXAMPLES: tuple[tuple[str, str, str, str], ...] = (
    # (robot line, conflict line, location, answer body)
    ("mobile_picker; capabilities: can navigate; cannot lift pallets",
     "a pallet blocks the aisle", "(7, 4)",
     " yes\nlocation: (7, 4)\nrequired: lift pallets\nreason: I cannot lift pallets.\n"),
    ("forklift; capabilities: can navigate; can lift pallets",
     "a pallet blocks the aisle", "(4, 5)",
     " no\nreason: I can lift pallets myself.\n"),
    ("mobile_picker; capabilities: can navigate; cannot lift",
     "a box stands in the cross aisle", "(10, 8)",
     " yes\nlocation: (10, 8)\nrequired: lift pallets; navigate\n"
     "reason: I cannot lift the box out of the way.\n"),
)

CAN_INSTRUCTION = (
    "Warehouse robots answer help requests. A robot can help when it has every required "
    "capability.\n\n"
)
CAN_EXAMPLES: tuple[tuple[str, str, str], ...] = (
    ("forklift; capabilities: can navigate; can lift pallets",
     "mobile_1 is blocked by a pallet at (7, 4); required: lift pallets",
     " yes\nuses: lift pallets; navigate\n"
     "offer: I will lift the pallet at (7, 4) out of the aisle.\n"),
    ("mobile_picker; capabilities: can navigate; cannot lift pallets",
     "mobile_2 is blocked by a pallet at (10, 5); required: lift pallets",
     " no\nreason: I cannot lift pallets.\n"),
    ("forklift; capabilities: can navigate; can lift pallets",
     "picker_3 is blocked by a box at (4, 3); required: lift pallets",
     " yes\nuses: lift pallets\n"
     "offer: I can move the box at (4, 3) away.\n"),
)

#: Token budget of the offer -> STL translation (a help task is short).
STL_MAX_TOKENS = 48
STL_INSTRUCTION = (
    "Translate each robot's help offer into a signal temporal logic (STL) task over named "
    "regions. pnp(p, q) means pick up the object at region p and place it at region q; "
    "F[a,b](x) eventually, G[a,b](x) always, x U[a,b] y until, ~ not, & and, | or, at(x,y) a "
    "cell."
)
#: Lifted examples (region names replaced by placeholders, see ``nl2tl.lift``): the prefix is
#: the same on every map. The plain help task comes last: a small base model tends to copy the
#: nearest example.
STL_EXAMPLES: tuple[tuple[str, str], ...] = (
    ("Move the pallet from prop_1 to prop_2 within 30 steps.",
     "pnp(prop_1, prop_2) & F[0,30](prop_2)"),
    ("I can lift the box at prop_1 and set it down at prop_2, then go to prop_3.",
     "pnp(prop_1, prop_2) & F(prop_3)"),
    ("I will pick up the pallet at prop_1 and place it at prop_2.",
     "pnp(prop_1, prop_2)"),
)


def need_help_grammar(location: Cell) -> str:
    """GBNF of the need-help answer: location forced to x_c, capabilities from the vocabulary."""
    loc = cell_text(location)
    return (
        f'root ::= " yes\\nlocation: {loc}\\nrequired: " caps "\\nreason: " text "\\n" '
        '| " no\\nreason: " text "\\n"\n'
        f"{_CAPS_RULES}\n{_TEXT_RULE}\n"
    )


def can_help_grammar() -> str:
    """GBNF of the can-help answer: the capabilities used and the offer text must be present."""
    return (
        'root ::= " yes\\nuses: " caps "\\noffer: " text "\\n" | " no\\nreason: " text "\\n"\n'
        f"{_CAPS_RULES}\n{_TEXT_RULE}\n"
    )


def need_help_prefix() -> str:
    """The fixed part of the need-help prompt: instruction and few-shot examples."""
    parts = [NEED_INSTRUCTION]
    for robot, scene, loc, answer in NEED_EXAMPLES:
        parts.append(f"Robot: {robot}\nConflict: {scene} at {loc}\nNeed help:{answer}\n")
    return "".join(parts)


def need_help_suffix(conflict: ConflictInfo, me: RobotProfile) -> str:
    """The per-call part of the need-help prompt: this robot and this conflict."""
    scene = conflict.description.strip().rstrip(".") or f"a {conflict.object_type or 'object'}"
    return (f"Robot: {me.robot_type}; capabilities: {me.capabilities}\n"
            f"Conflict: {scene} at {cell_text(conflict.cell)}\nNeed help:")


def need_help_prompt(conflict: ConflictInfo, me: RobotProfile) -> str:
    """Few-shot completion prompt of the need-help decision (base model, no chat template)."""
    return need_help_prefix() + need_help_suffix(conflict, me)


def can_help_prefix() -> str:
    """The fixed part of the can-help prompt: instruction and few-shot examples."""
    parts = [CAN_INSTRUCTION]
    for robot, req, answer in CAN_EXAMPLES:
        parts.append(f"Robot: {robot}\nRequest: {req}\nCan help:{answer}\n")
    return "".join(parts)


def can_help_suffix(request: RequestInfo, me: RobotProfile) -> str:
    """The per-call part of the can-help prompt: this robot's kind and this request.

    Whether a robot can help depends on its capabilities, not on where it stands (the planner
    prices the distance in tau_help), so the question names no position: robots of one kind ask
    the same question and the shared model answers it once (``llm_service.AnswerMemo``).
    """
    required = "; ".join(request.required_capabilities) or "unknown"
    scene = request.conflict_description.strip().rstrip(".") or "a conflict"
    return (f"Robot: {me.robot_type}; capabilities: {me.capabilities}\n"
            f"Request: {request.requester_id} is blocked by {scene} at "
            f"{cell_text(request.conflict_cell)}; required: {required}\nCan help:")


def can_help_prompt(request: RequestInfo, me: RobotProfile) -> str:
    """Few-shot completion prompt of the can-help decision."""
    return can_help_prefix() + can_help_suffix(request, me)


def stl_prefix() -> str:
    """The fixed part of the offer->STL prompt (lifted examples; no map names)."""
    from help_agent import nl2tl

    return nl2tl.prompt_prefix(STL_EXAMPLES, instruction=STL_INSTRUCTION, label="STL")


def stl_query(answer: HelpAnswer, site: HelpSite) -> str:
    """The sentence to translate: the offer's own words and where the object is to go.

    No robot id, cell or distance: those do not change the help task, and leaving them out lets
    helpers that gave the same offer share one translation.
    """
    words = answer.words.strip() or (f"I will pick up the pallet at {site.help_region} and "
                                     f"place it at {site.drop_region}.")
    if not words.endswith((".", "!", "?")):
        words += "."
    return f"{words} The object stands at {site.help_region} and {site.drop_region} is free."


def stl_grammar_for(placeholders: Sequence[str]) -> str:
    """GBNF of a help task over the lifted placeholders (regions only, no raw cells)."""
    from stl_planner import grammar as stl_grammar

    return stl_grammar.gbnf(regions=list(placeholders), allow_at=False)


_NEED_RE = re.compile(r"^\s*yes\nlocation: \((-?\d+), (-?\d+)\)\nrequired: ([^\n]+)\n"
                      r"reason: ([^\n]*)\n?$")
_CAN_RE = re.compile(r"^\s*yes\nuses: ([^\n]+)\noffer: ([^\n]*)\n?$")
_NO_RE = re.compile(r"^\s*no\nreason: ([^\n]*)\n?$")


class LlmReasoner:
    """Grammar-constrained reasoning with a base language model (``help_agent.llm``)."""

    backend = "llm"

    def __init__(self, model: Any, *, log: LogFn | None = None, max_tokens: int = 64,
                 backend: str = "llm") -> None:
        self.model = model
        self.backend = backend
        self.log = log or (lambda record: None)
        self.max_tokens = max_tokens
        self._template = TemplateReasoner()
        register = getattr(model, "register_prefix", None)
        if register is not None:              # a shared model caches these prefixes' KV state
            for prefix in (need_help_prefix(), can_help_prefix(), stl_prefix()):
                register(prefix)

    def _service_fields(self) -> dict[str, Any]:
        """llm_node's timings of the last call (queue wait vs. time in the model)."""
        last = getattr(self.model, "last", None)
        if last is None or last.prompt_eval_tokens < 0:
            return {}
        return {"queue_seconds": round(last.queue_seconds, 4),
                "model_seconds": round(last.model_seconds, 4),
                "prompt_eval_tokens": last.prompt_eval_tokens,
                "prefix_cache": last.prefix_cache}

    def _generate(self, step: str, prompt: str, grammar: str) -> str | None:
        from help_agent.llm import LanguageModelError

        start = time.perf_counter()
        try:
            out = self.model.generate(prompt, grammar=grammar, max_tokens=self.max_tokens,
                                      stop=("\n\n",), temperature=0.0, seed=0)
        except LanguageModelError as exc:
            self.log({"event": "llm", "step": step, "model": getattr(self.model, "name", "?"),
                      "prompt": prompt, "error": str(exc),
                      "seconds": time.perf_counter() - start})
            return None
        self.log({"event": "llm", "step": step, "model": getattr(self.model, "name", "?"),
                  "prompt": prompt, "grammar": grammar, "response": out.text,
                  "seconds": out.seconds, "prompt_tokens": out.prompt_tokens,
                  "completion_tokens": out.completion_tokens, "constrained": out.constrained,
                  **self._service_fields()})
        return out.text

    def need_help(self, conflict: ConflictInfo, me: RobotProfile) -> NeedHelp:
        guard_needed, guard_required, guard_reason = _check_need(conflict, me)
        text = self._generate("need_help", need_help_prefix() + need_help_suffix(conflict, me),
                              need_help_grammar(conflict.cell))
        parsed = _NEED_RE.match(text) if text is not None else None
        declined = _NO_RE.match(text) if text is not None and parsed is None else None
        if parsed is None and declined is None:
            result = self._template.need_help(conflict, me)
            return NeedHelp(**{**result.__dict__, "source": "template-fallback"})
        llm_needed = parsed is not None
        if llm_needed != guard_needed:
            result = self._template.need_help(conflict, me)
            self.log({"event": "llm_overruled", "step": "need_help", "llm": llm_needed,
                      "guard": guard_needed, "reason": guard_reason})
            return NeedHelp(**{**result.__dict__, "source": "llm-overruled"})
        if not llm_needed:
            return NeedHelp(False, conflict.cell, (), "", declined.group(1).strip(), "llm")
        required = tuple(dict.fromkeys(p.strip() for p in parsed.group(3).split(";") if p.strip()))
        # the capabilities the guard knows are missing must be asked for, whatever the model lists
        for ability in guard_required:
            phrase = CAPABILITY_PHRASES[ability]
            if phrase not in required:
                required = (phrase, *required)
        reason = parsed.group(4).strip().rstrip(".") or guard_reason
        description = request_text(conflict, me, [ability_of(p) or p for p in required], reason)
        return NeedHelp(True, conflict.cell, required, description, reason, "llm")

    def can_help(self, request: RequestInfo, me: RobotProfile, *, distance: int | None,
                 site: HelpSite) -> HelpAnswer:
        guard_ok, guard_uses, guard_reason = _check_can(request, me)
        text = self._generate("can_help", can_help_prefix() + can_help_suffix(request, me),
                              can_help_grammar())
        parsed = _CAN_RE.match(text) if text is not None else None
        declined = _NO_RE.match(text) if text is not None and parsed is None else None
        if parsed is None and declined is None:
            result = self._template.can_help(request, me, distance=distance, site=site)
            return HelpAnswer(**{**result.__dict__, "source": "template-fallback"})
        if (parsed is not None) != guard_ok:
            result = self._template.can_help(request, me, distance=distance, site=site)
            self.log({"event": "llm_overruled", "step": "can_help", "llm": parsed is not None,
                      "guard": guard_ok, "reason": guard_reason})
            return HelpAnswer(**{**result.__dict__, "source": "llm-overruled"})
        if parsed is None:
            return HelpAnswer(False, (), "", declined.group(1).strip().rstrip("."), "llm")
        abilities = parse_capabilities(me.capabilities)
        uses = tuple(p for p in dict.fromkeys(s.strip() for s in parsed.group(1).split(";"))
                     if p and abilities.get(ability_of(p) or "", False))
        uses = uses or tuple(CAPABILITY_PHRASES[a] for a in guard_uses)
        offer = parsed.group(2).strip()
        # the requester must read where and what: keep the model's words, add the facts
        facts = offer_text(request, me, [ability_of(p) or p for p in uses], distance, site)
        return HelpAnswer(True, uses, f"{offer} [{facts}]" if offer else facts, "", "llm",
                          words=offer)

    def help_stl(self, request: RequestInfo, answer: HelpAnswer, me: RobotProfile, *,
                 site: HelpSite, regions: Sequence[str]) -> HelpStl:
        from help_agent import nl2tl

        allowed = list(dict.fromkeys([*regions, site.help_region, site.drop_region]))
        query = stl_query(answer, site)
        # lifted: every region name in the sentence becomes prop_i (restored afterwards)
        phrases = [(name, name) for name in allowed]
        result = nl2tl.translate_lifted(self.model, query, phrases, STL_EXAMPLES,
                                        grammar_for=stl_grammar_for, grammar_in_prompt=None,
                                        regions=allowed, instruction=STL_INSTRUCTION,
                                        label="STL", max_tokens=STL_MAX_TOKENS)
        lifted_query, _ = nl2tl.lift(query, phrases)
        self.log({"event": "llm", "step": "offer_to_stl", "model": getattr(self.model, "name", "?"),
                  "prompt": stl_prefix() + nl2tl.prompt_suffix(lifted_query, label="STL"),
                  "response": result.raw, "stl": result.text, "valid": result.valid,
                  "error": result.error, "seconds": result.seconds,
                  "prompt_tokens": result.prompt_tokens,
                  "completion_tokens": result.completion_tokens,
                  "constrained": result.constrained, "lifted": result.lifted,
                  **self._service_fields()})
        if not result.valid:
            return HelpStl(site.canonical_stl, "template",
                           f"LLM STL not usable: {result.error or 'invalid'}")
        return HelpStl(result.text, "llm")


def _client_id_from_argv(argv: Sequence[str]) -> str:
    """The robot's namespace from its ``--ros-args -r __ns:=/<robot>`` (a fallback client id)."""
    for arg in argv:
        if arg.startswith("__ns:="):
            return arg.split(":=", 1)[1].strip("/").split("/")[-1]
    return ""


def make_reasoner(backend: str, *, model_path: str = "", model: Any = None,
                  log: LogFn | None = None, n_ctx: int = 2048,
                  n_threads: int | None = None, client_id: str = "", service: str = "",
                  timeout: float | None = None) -> Reasoner:
    """Reasoner for ``backend``.

    ``llm`` asks llm_node's Generate ``service`` (default ``names.LLM_SERVICE``) as
    ``client_id`` (default: the process's ROS namespace, else ``pid<N>``), waiting at most
    ``timeout`` s a call (default: ``$HELP_LLM_TIMEOUT``, else 60 s); ``llm-local`` loads
    ``model_path`` in this process (default: Gemma 3 270M GGUF). Raises ``ValueError`` for an
    unknown backend and ``LanguageModelError`` when the model cannot be loaded, so the caller
    can report it and fall back.
    """
    name = backend.strip().lower()
    if name == "template":
        return TemplateReasoner()
    if name == "llm":
        if model is None:
            import os
            import sys

            from help_agent.llm import ServiceLanguageModel

            who = client_id or _client_id_from_argv(sys.argv) or f"pid{os.getpid()}"
            if timeout is None:
                try:
                    timeout = float(os.environ.get("HELP_LLM_TIMEOUT", "60"))
                except ValueError:
                    timeout = 60.0
            model = ServiceLanguageModel(who, service=service, timeout=max(timeout, 1.0))
        return LlmReasoner(model, log=log, backend="llm")
    if name == "llm-local":
        if model is None:
            from help_agent.llm import LlamaCppModel

            model = LlamaCppModel(model_path or None, n_ctx=n_ctx, n_threads=n_threads or None)
        return LlmReasoner(model, log=log, backend="llm-local")
    raise ValueError(f"unknown llm_backend {backend!r}; expected one of {', '.join(BACKENDS)}")
