"""Tokenizer of the tiny VLA, trained locally with ``tokenizers`` on the data's text.

A BPE whose merges never cross a word boundary: a regex pre-tokenizer (GPT-2 style) cuts text into
words with their leading space (" left", " car", " arrives"), runs of punctuation ("[-", "]", "."),
single digits and whitespace, and BPE merges only inside those pieces. So vehicle names, states and
numbers are reusable pieces shared by memory, questions and rationales: the memory's "left car"
and the question's "2. left car arrives" contain the same " left" / " car" tokens, and "-5.2s" is
"-", "5", ".", "2", "s" (each digit its own token, so ages and times are compositional). On the
templated all-way-stop language almost every word becomes one token, the vocabulary stays small
(a few hundred pieces) and a memory entry costs roughly its word count plus punctuation.

Departure from the previous version (phrase-level BPE, whole sentences as single tokens): prompts
are about 3x longer in tokens; the tiny model's ``max_positions`` must cover the longest prompt
(measured in the H5b report).

The grammar's special tokens and the trajectory tokens ``<i0>..<iN-1>`` are atomic added tokens
(never split, never merged); decoding concatenates pieces (Fuse), so decode(encode(x)) == x for
text over the alphabet.
"""

from __future__ import annotations

from typing import Iterable

from tokenizers import Regex, Tokenizer, decoders, models, pre_tokenizers, trainers

from admemo.agent.grammar import SPECIAL_TOKENS, traj_token

PAD, BOS, EOS, UNK = "<|pad|>", "<|bos|>", "<|eos|>", "<|unk|>"


PIECES = r" ?[A-Za-z]+| ?[0-9]| ?[^\sA-Za-z0-9]+|\s+(?!\S)|\s+"
"""Pre-tokenizer pieces: a word with its leading space, one digit, a run of punctuation, whitespace."""


def build_tokenizer(corpus: Iterable[str], n_bins: int, vocab_size: int = 3000, min_frequency: int = 3) -> Tokenizer:
    """Train the BPE on ``corpus`` (texts). ``vocab_size`` bounds the learned pieces (templated text
    learns far fewer); special and trajectory tokens come on top, trajectory ids consecutive."""
    tok = Tokenizer(models.BPE(unk_token=UNK))
    tok.pre_tokenizer = pre_tokenizers.Split(Regex(PIECES), behavior="isolated")
    tok.decoder = decoders.Fuse()
    specials = [PAD, BOS, EOS, UNK, *SPECIAL_TOKENS, *(traj_token(i) for i in range(n_bins))]
    alphabet = sorted(set("abcdefghijklmnopqrstuvwxyzABCDEFGHIJKLMNOPQRSTUVWXYZ0123456789 .,;:!?'\"()[]<>=-+*/_\n%"))
    trainer = trainers.BpeTrainer(vocab_size=vocab_size + len(specials), min_frequency=min_frequency,
                                  special_tokens=specials, initial_alphabet=alphabet, show_progress=False,
                                  max_token_length=64)
    tok.train_from_iterator(corpus, trainer)
    return tok


class TextCodec:
    """Thin wrapper: text <-> ids, the ids of the special and trajectory tokens."""

    def __init__(self, tok: Tokenizer, n_bins: int):
        self.tok, self.n_bins = tok, n_bins
        self.pad_id, self.bos_id, self.eos_id = (tok.token_to_id(t) for t in (PAD, BOS, EOS))
        self.traj_ids = [tok.token_to_id(traj_token(i)) for i in range(n_bins)]
        self.traj_base = self.traj_ids[0]
        if self.traj_ids != list(range(self.traj_base, self.traj_base + n_bins)):
            raise ValueError("trajectory tokens must have consecutive ids")
        self.special = {t: tok.token_to_id(t) for t in SPECIAL_TOKENS}

    @property
    def vocab_size(self) -> int:
        return self.tok.get_vocab_size()

    def encode(self, text: str) -> list[int]:
        return self.tok.encode(text, add_special_tokens=False).ids

    def decode(self, ids) -> str:
        return self.tok.decode([int(i) for i in ids], skip_special_tokens=False)

    def save(self, path: str) -> None:
        self.tok.save(path)

    @staticmethod
    def load(path: str, n_bins: int) -> "TextCodec":
        return TextCodec(Tokenizer.from_file(path), n_bins)
