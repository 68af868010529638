"""VLM backend: answer parsing, and the transformers code path with a tiny random model.

The tiny model is built here (random weights, a tokenizer trained on a few sentences), saved to
a temp dir and loaded through the same ``VlmDetector`` code path a real checkpoint uses. Its
text is noise: the test checks that the pipeline runs and returns a well-formed report, not
what the report says.
"""

from __future__ import annotations

import os

import numpy as np
import pytest

from warehouse_sim.vlm_detector import VlmLoadError, build_question, parse_vlm_answer
from warehouse_testing import optional_dependency

VLM_MODULES = ("torch", "transformers", "tokenizers", "PIL")


def require_vlm_stack() -> None:
    """Skip without the VLM stack -- a failure under WAREHOUSE_HELP_STRICT=1, because
    scripts/setup.sh installs requirements-vlm.txt unless WAREHOUSE_HELP_NO_VLM is set."""
    if os.environ.get("WAREHOUSE_HELP_NO_VLM"):
        pytest.skip("WAREHOUSE_HELP_NO_VLM is set: setup.sh did not install the VLM stack")
    for module in VLM_MODULES:
        optional_dependency(module, "the VLM backend (requirements-vlm.txt)")


@pytest.fixture
def vlm_stack() -> None:
    require_vlm_stack()


needs_torch = pytest.mark.usefixtures("vlm_stack")


def test_parse_full_answer():
    parsed = parse_vlm_answer(
        "BLOCKED pallet AT (7, 2) FOR 0 STEPS. A pallet covers 100% of the picking aisle.",
        fallback_cell=(7, 1), plausible_cells={(7, 1), (7, 2), (7, 3)})
    assert parsed.verdict == "blocked" and parsed.object_type == "pallet"
    assert parsed.cell == (7, 2) and parsed.cell_from_answer
    assert parsed.duration == 0 and parsed.duration_from_answer
    assert parsed.blocked_fraction == 1.0


def test_parse_clear_and_garbage_fall_back_safely():
    assert parse_vlm_answer("CLEAR", (1, 1)).verdict == "clear"
    garbage = parse_vlm_answer("\u0120xq 99 zz", fallback_cell=(4, 2))
    assert garbage.verdict == "unknown" and garbage.cell == (4, 2)
    assert not garbage.cell_from_answer and garbage.duration == 0
    off_map = parse_vlm_answer("blocked at (99, 99) for 3 steps", (4, 2), {(4, 2)})
    assert off_map.cell == (4, 2) and off_map.duration == 3
    assert parse_vlm_answer("", (0, 0)).description


def test_question_states_the_answer_format():
    question = build_question((7, 0), (0, 1), [(7, 1), (7, 2)])
    assert "(7, 0)" in question and "south" in question and "BLOCKED" in question


def test_missing_model_dir_is_a_readable_error(tmp_path):
    from warehouse_sim.vlm_detector import VlmDetector

    with pytest.raises(VlmLoadError, match="no config.json"):
        VlmDetector(tmp_path / "nothing")


def _tiny_idefics3(path) -> None:
    """Random-weight SmolVLM/Idefics3 with tiny dims and an offline-built tokenizer."""
    import torch
    from tokenizers import Tokenizer, decoders, models, pre_tokenizers, trainers
    from transformers import (
        Idefics3Config,
        Idefics3ForConditionalGeneration,
        PreTrainedTokenizerFast,
    )
    from transformers.models.idefics3 import Idefics3Processor
    from transformers.models.idefics3.image_processing_pil_idefics3 import Idefics3ImageProcessorPil

    torch.manual_seed(0)
    special = ["<unk>", "<s>", "</s>", "<pad>", "<fake_token_around_image>", "<image>",
               "<global-img>", "<end_of_utterance>"]
    special += [f"<row_{i}_col_{j}>" for i in range(1, 7) for j in range(1, 7)]
    tokenizer = Tokenizer(models.BPE(unk_token="<unk>"))
    tokenizer.pre_tokenizer = pre_tokenizers.ByteLevel(add_prefix_space=False)
    tokenizer.decoder = decoders.ByteLevel()
    trainer = trainers.BpeTrainer(vocab_size=320, special_tokens=special,
                                  initial_alphabet=pre_tokenizers.ByteLevel.alphabet())
    tokenizer.train_from_iterator(
        ["BLOCKED pallet AT (7, 2) FOR 0 STEPS. A pallet blocks the picking aisle.", "CLEAR",
         "You are the front camera of a warehouse robot."], trainer)
    fast = PreTrainedTokenizerFast(tokenizer_object=tokenizer, bos_token="<s>", eos_token="</s>",
                                   unk_token="<unk>", pad_token="<pad>")
    image_processor = Idefics3ImageProcessorPil(
        do_image_splitting=False, size={"longest_edge": 32}, max_image_size={"longest_edge": 32})
    template = ("{% for m in messages %}{{ m['role'] }}:{% for c in m['content'] %}"
                "{% if c['type'] == 'image' %}<image>{% else %}{{ c['text'] }}{% endif %}"
                "{% endfor %}<end_of_utterance>{% endfor %}"
                "{% if add_generation_prompt %}assistant:{% endif %}")
    # image_seq_len = (image_size / patch_size)^2 / scale_factor^2 = (32 / 8)^2 / 4
    processor = Idefics3Processor(image_processor=image_processor, tokenizer=fast,
                                  image_seq_len=4, chat_template=template)
    config = Idefics3Config(
        vision_config={"hidden_size": 16, "intermediate_size": 32, "num_hidden_layers": 1,
                       "num_attention_heads": 2, "image_size": 32, "patch_size": 8},
        text_config={"model_type": "llama", "vocab_size": len(fast), "hidden_size": 32,
                     "intermediate_size": 64, "num_hidden_layers": 1, "num_attention_heads": 2,
                     "num_key_value_heads": 2, "max_position_embeddings": 512,
                     "pad_token_id": fast.pad_token_id, "bos_token_id": fast.bos_token_id,
                     "eos_token_id": fast.eos_token_id},
        scale_factor=2, image_token_id=fast.convert_tokens_to_ids("<image>"),
        pad_token_id=fast.pad_token_id)
    Idefics3ForConditionalGeneration(config).save_pretrained(path)
    processor.save_pretrained(path)


@needs_torch
def test_tiny_vlm_runs_end_to_end(tmp_path):
    from warehouse_sim.camera import render_robot_view
    from warehouse_sim.scenario import load_gridmap
    from warehouse_sim.vlm_detector import VlmDetector
    from warehouse_sim.world import World

    model_dir = tmp_path / "tiny-idefics3"
    _tiny_idefics3(model_dir)
    world = World(load_gridmap())
    world.add_robot("me", (7, 0))
    world.set_plan("me", [(7, y) for y in range(0, 6)], 1)
    world.add_pallet((7, 3))
    image = render_robot_view(world, "me")
    robot = world.robots["me"]

    vlm = VlmDetector(model_dir, max_new_tokens=8, on_unparsable="report")
    assert vlm.name == "vlm:tiny-idefics3"
    report, parsed = vlm.describe(image, robot.cell, robot.heading(), robot.remaining_path())
    assert isinstance(report.description, str) and report.description
    assert isinstance(report.extra["raw_answer"], str)
    assert report.extra["verdict"] == parsed.verdict in ("blocked", "clear", "unknown")
    assert all(isinstance(v, int) for v in report.cell)
    if parsed.cell_from_answer:
        assert report.cell in {(x, y) for x in range(1, 14) for y in range(1, 7)}
    else:
        assert report.cell == (7, 1)            # fallback: the next cell of the robot's path
    assert 0.0 <= report.confidence <= 1.0 and report.duration >= 0
    assert report.detector == "vlm:tiny-idefics3"
    assert np.isfinite(report.blocked_fraction)
    detected = vlm.detect(image, robot.cell, robot.heading(), robot.remaining_path())
    assert (detected is None) == (parsed.verdict == "clear")   # greedy decoding: same answer
