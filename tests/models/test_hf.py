"""The hf backend on a tiny random-weight Qwen2-VL built from a config (nothing downloaded)."""

import numpy as np
import pytest
import torch

transformers = pytest.importorskip("transformers")


def tiny_qwen2vl(n_bins=16):
    from tokenizers import Tokenizer, decoders, models, pre_tokenizers, trainers
    from transformers import (PreTrainedTokenizerFast, Qwen2VLConfig, Qwen2VLForConditionalGeneration,
                              Qwen2VLImageProcessor)

    from admemo.models.hf.modeling_hf import HFVLA, HFVLAConfig

    tok = Tokenizer(models.BPE(unk_token="<unk>"))
    tok.pre_tokenizer = pre_tokenizers.ByteLevel(add_prefix_space=False)
    tok.decoder = decoders.ByteLevel()
    specials = ["<unk>", "<|endoftext|>", "<|vision_start|>", "<|vision_end|>", "<|image_pad|>", "<|video_pad|>"]
    tok.train_from_iterator(["The left car stays still. Drive. Memory: Question: Options: A. B. C. Answer:"] * 20,
                            trainers.BpeTrainer(vocab_size=400, special_tokens=specials,
                                                initial_alphabet=pre_tokenizers.ByteLevel.alphabet(), show_progress=False))
    ht = PreTrainedTokenizerFast(tokenizer_object=tok, unk_token="<unk>", eos_token="<|endoftext|>", pad_token="<|endoftext|>")
    ip = Qwen2VLImageProcessor(min_pixels=28 * 28 * 4, max_pixels=28 * 28 * 8)
    ids = ht.convert_tokens_to_ids
    cfg = Qwen2VLConfig(vocab_size=len(ht), hidden_size=32, intermediate_size=64, num_hidden_layers=2, num_attention_heads=4,
                        num_key_value_heads=2, vision_config=dict(depth=1, embed_dim=16, hidden_size=32, num_heads=2, mlp_ratio=2,
                                                                  patch_size=14, spatial_merge_size=2, in_chans=3),
                        image_token_id=ids("<|image_pad|>"), video_token_id=ids("<|video_pad|>"),
                        vision_start_token_id=ids("<|vision_start|>"), vision_end_token_id=ids("<|vision_end|>"),
                        rope_scaling=dict(type="mrope", mrope_section=[2, 1, 1]), bos_token_id=None, eos_token_id=ids("<|endoftext|>"))
    torch.manual_seed(0)
    return HFVLA(Qwen2VLForConditionalGeneration(cfg), ht, ip, HFVLAConfig(n_bins=n_bins, traj_stride=8, hist_stride=5))


def test_hf_sample_score_save_load(tmp_path, tiny_data):
    from admemo.agent.grammar import render_driving
    from admemo.models.base import PromptInput
    from admemo.models.loading import load_policy
    from admemo.rollout.engine import run_rollouts
    from admemo.schema import read_clips
    from admemo.training.sft import spec_for

    m = tiny_qwen2vl()
    text = render_driving("Stay.", "The left car stays still.", [1, 2, 15])
    assert m.decode(m.encode_response(text)) == text
    img = np.full((2, 64, 128, 3), 90, np.uint8)
    prompts = [PromptInput("<|image|><|image|> Drive.", img, "k"), PromptInput("<|image|><|image|> Memory: Drive.", img, "k")]
    out = m.generate(prompts, max_new_tokens=4, generator=torch.Generator().manual_seed(0))
    assert all(1 <= len(o.ids) <= 4 and len(o.logps) == len(o.ids) for o in out)
    lp, mask = m.score(prompts, [o.ids for o in out], 0.6)
    np.testing.assert_allclose(lp[0][mask[0]].detach().numpy(), out[0].logps, atol=1e-5)
    m.save_pretrained(tmp_path / "hf")
    m2 = load_policy(tmp_path / "hf")
    lp2, _ = m2.score(prompts, [o.ids for o in out], 0.6)
    torch.testing.assert_close(lp, lp2)
    clip = next(read_clips(tiny_data / "test.parquet"))
    res = run_rollouts(m, spec_for(m, "ours", 4), [clip], 2, max_new_tokens=3)
    assert len(res.records) == 2 * len(clip.keyframes) + 2


def test_hf_sequence_length_is_the_scoring_pass_length():
    from admemo.models.base import PromptInput
    m = tiny_qwen2vl()
    for shape, n in (((64, 128), 2), ((90, 60), 1), ((64, 128), 0)):
        img = np.full((n, *shape, 3), 90, np.uint8) if n else None
        p = PromptInput("<|image|>" * n + " Memory: Drive.", img, None)
        resp = m.encode_response("The left car stays still.")
        assert m.sequence_length(p, resp) == m._inputs([p], [resp])["input_ids"].shape[1]
    with pytest.raises(ValueError, match="placeholders"):
        m.sequence_length(PromptInput("<|image|> Drive.", np.zeros((2, 64, 128, 3), np.uint8)), [1])
