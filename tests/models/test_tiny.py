import numpy as np
import pytest
import torch

from admemo.agent.grammar import MEM_END, TRAJ_START, render_driving
from admemo.models.loading import load_policy
from admemo.schema import read_clips
from admemo.training.samples import clip_samples
from admemo.training.sft import spec_for


def _samples(model, tiny_data, n=3):
    clip = next(read_clips(tiny_data / "sft.parquet"))
    return clip_samples(spec_for(model, "ours", 30), clip)[:n]


def test_tokenizer_atomic_specials_and_roundtrip(tiny_model_factory):
    m = tiny_model_factory()
    text = render_driving("Stay stopped.", "The left car stays still. The ego vehicle is stopping.", [3, 17, 0, 127])
    ids = m.encode_response(text)
    assert m.decode(ids) == text
    assert m.codec.special[TRAJ_START] in ids and m.codec.special[MEM_END] in ids
    traj = [i for i in ids if m.codec.traj_base <= i < m.codec.traj_base + m.config.n_bins]
    assert [i - m.codec.traj_base for i in traj] == [3, 17, 0, 127]


def test_generate_logps_match_score(tiny_model_factory, tiny_data):
    m = tiny_model_factory()
    s = _samples(m, tiny_data, 2)
    out = m.generate([x.prompt for x in s], temperature=1.0, top_p=1.0, max_new_tokens=6,
                     generator=torch.Generator().manual_seed(0))
    lp, mask = m.score([x.prompt for x in s], [o.ids for o in out])
    for b, o in enumerate(out):
        np.testing.assert_allclose(lp[b][mask[b]].detach().numpy(), o.logps, atol=1e-4)


def test_score_rows_are_independent_of_the_batch_padding(tiny_model_factory, tiny_data):
    """Right-padded unmasked pass == each row alone with no padding (its plain causal forward), for rows of very
    different lengths; a response token that happens to be the image token stays an ordinary token."""
    m = tiny_model_factory()
    clip = next(read_clips(tiny_data / "sft.parquet"))
    s = clip_samples(spec_for(m, "ours", 30), clip)
    s = [s[0], s[-1], s[len(s) // 2]]  # first keyframe (no memory), the VQA sample, a middle one
    r = [m.encode_response(x.target) for x in s]
    r[2] = r[2][:3] + [m.image_id] + r[2][3:]
    assert len({m.sequence_length(x.prompt, t) for x, t in zip(s, r)}) == 3
    lp, mask = m.score([x.prompt for x in s], r)
    assert mask.sum(1).tolist() == [len(t) for t in r]
    for b, (x, t) in enumerate(zip(s, r)):
        ids = torch.tensor(m._prompt_ids(x.prompt.text) + t)[None]
        assert ids.shape[1] == m.sequence_length(x.prompt, t)
        emb = m._embed(ids, m._images([x.prompt]), [ids.shape[1] - len(t)])
        logits = m.lm(inputs_embeds=emb).logits[0, -len(t) - 1:-1]
        alone = torch.log_softmax(logits, -1).gather(1, torch.tensor(t)[:, None])[:, 0]
        torch.testing.assert_close(lp[b][mask[b]], alone, rtol=1e-4, atol=1e-5)


def test_save_load_roundtrip(tiny_model_factory, tiny_data, tmp_path):
    m = tiny_model_factory()
    s = _samples(m, tiny_data)
    m.save_pretrained(tmp_path / "m")
    m2 = load_policy(tmp_path / "m")
    r = [m.encode_response(x.target) for x in s]
    a, _ = m.score([x.prompt for x in s], r)
    b, _ = m2.score([x.prompt for x in s], r)
    torch.testing.assert_close(a, b)
    assert m2.lm.lm_head.weight.data_ptr() == m2.lm.get_input_embeddings().weight.data_ptr()  # still tied


def test_image_encoding_shared_by_key(tiny_model_factory, tiny_data):
    m = tiny_model_factory()
    s = _samples(m, tiny_data, 1)[0]
    calls = []
    h = m.vision.register_forward_hook(lambda *a: calls.append(1))
    m.generate([s.prompt] * 4, max_new_tokens=2)
    h.remove()
    assert len(calls) == 1


def test_sampling_is_seeded(tiny_model_factory, tiny_data):
    m = tiny_model_factory()
    s = _samples(m, tiny_data, 2)
    a = m.generate([x.prompt for x in s], max_new_tokens=8, generator=torch.Generator().manual_seed(3))
    b = m.generate([x.prompt for x in s], max_new_tokens=8, generator=torch.Generator().manual_seed(3))
    assert [x.ids for x in a] == [x.ids for x in b]


def test_image_encoder_variants_and_models_saved_before_them(tiny_model_factory, tmp_path):
    """New models max-pool standardised pixels; a config.json without the fields loads the encoder it was saved with."""
    import json
    m = tiny_model_factory()
    assert (m.config.vision_pool, m.config.vision_center) == ("max", True)
    assert isinstance(m.vision.net[-1], torch.nn.AdaptiveMaxPool2d) and m.vision.center
    x = torch.rand(3, 3, 64, 128)
    with torch.no_grad():
        new = m.vision(x)
    m.save_pretrained(tmp_path / "new")
    assert load_policy(tmp_path / "new").config.vision_pool == "max"
    cfg = json.loads((tmp_path / "new" / "config.json").read_text())
    for k in ("vision_pool", "vision_center"):
        del cfg[k]
    (tmp_path / "new" / "config.json").write_text(json.dumps(cfg))
    old = load_policy(tmp_path / "new")
    assert (old.config.vision_pool, old.config.vision_center) == ("avg", False)
    assert isinstance(old.vision.net[-1], torch.nn.AdaptiveAvgPool2d) and not old.vision.center
    with torch.no_grad():  # same weights, the old computation: avg-pool of the raw [0, 1] pixels
        f = old.vision.net(x)
        torch.testing.assert_close(old.vision(x), old.vision.proj(f.flatten(2).transpose(1, 2)))
        assert not torch.allclose(old.vision(x), new)
    old.save_pretrained(tmp_path / "resaved")  # saving again writes the fields: it stays the old encoder
    assert json.loads((tmp_path / "resaved" / "config.json").read_text())["vision_pool"] == "avg"


def test_vision_pool_is_checked():
    from admemo.models.tiny.configuration_tiny import TinyVLAConfig
    with pytest.raises(Exception, match="vision_pool"):
        TinyVLAConfig(vision_pool="median")
