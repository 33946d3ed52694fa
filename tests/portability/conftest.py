"""Fixtures of the portability tests: a tiny random Lingo-Judge (DeBERTa-v2 + a local word-level tokenizer)."""

import pytest


@pytest.fixture(scope="session")
def judge_dir(tmp_path_factory):
    torch = pytest.importorskip("torch")
    from tokenizers import Tokenizer, models, pre_tokenizers, processors
    from transformers import DebertaV2Config, DebertaV2ForSequenceClassification, PreTrainedTokenizerFast
    words = "question answer student : is it safe to go ? no , a car crossing . yes red what colour the light".split()
    vocab = {t: i for i, t in enumerate(["[PAD]", "[UNK]", "[CLS]", "[SEP]"] + sorted(set(words)))}
    tok = Tokenizer(models.WordLevel(vocab, unk_token="[UNK]"))
    tok.pre_tokenizer = pre_tokenizers.Sequence([pre_tokenizers.Whitespace()])
    tok.post_processor = processors.TemplateProcessing(single="[CLS] $A [SEP]", special_tokens=[("[CLS]", 2), ("[SEP]", 3)])
    ht = PreTrainedTokenizerFast(tokenizer_object=tok, unk_token="[UNK]", pad_token="[PAD]", cls_token="[CLS]", sep_token="[SEP]")
    torch.manual_seed(0)
    cfg = DebertaV2Config(vocab_size=len(vocab), hidden_size=16, num_hidden_layers=1, num_attention_heads=2,
                          intermediate_size=32, max_position_embeddings=256, num_labels=1, pad_token_id=0)
    d = tmp_path_factory.mktemp("judge")
    DebertaV2ForSequenceClassification(cfg).save_pretrained(d)
    ht.save_pretrained(d)
    return d
