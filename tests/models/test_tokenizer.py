import itertools

from admemo.agent.grammar import MEM_END, MEM_START, TRAJ_END, TRAJ_START, render_driving
from admemo.models.tiny.tokenizer import TextCodec, build_tokenizer

VEH = ["ego", "left car", "right car", "ahead car", "first left car", "second left car"]
STATES = ["approaches", "almost arrives", "arrives", "waits", "starts moving", "passes"]


def _corpus():
    for (v, s), age in zip(itertools.product(VEH, STATES), itertools.cycle(range(1, 40))):
        yield f"Memory:\n[-{0.4 * age:.1f}s] {v} {s}; right car waits\n[-{0.4 * age + 0.4:.1f}s] {v} waits"
        yield f"Question: Determine the order. 1. {v} arrives at the crossing 2. left car arrives at the crossing"
        yield f"{MEM_START} {v} {s} {MEM_END} The {v} arrives at the crossing {age}.{age % 10} seconds ago."


def _codec(n_bins=16):
    return TextCodec(build_tokenizer(list(_corpus()) * 3, n_bins, min_frequency=2), n_bins)


def _pieces(c, text):
    return [c.decode([i]) for i in c.encode(text)]


def test_words_are_reusable_pieces():
    c = _codec()
    assert _pieces(c, " left car arrives") == [" left", " car", " arrives"]
    # the memory's vehicle name and the question's share their tokens
    mem = c.encode("[-1.2s] left car arrives; ego waits")
    q = c.encode("2. left car arrives at the crossing")
    assert c.encode(" left car arrives")[0] in mem and set(c.encode(" left car arrives")) <= set(q)
    assert all(" " not in p[1:] for p in c.tok.get_vocab())  # no piece crosses a word boundary
    assert c.vocab_size < 400  # small: words + age stamps + numbers + sub-pieces + specials + 16 trajectory tokens


def test_age_stamps_are_single_tokens_and_numbers_stay_apart_from_words():
    c = _codec()
    assert _pieces(c, "[-12.4s]") == ["[-12.4s]"]  # a stamp of the corpus: one token
    assert _pieces(c, "[-1.2s] left car arrives") == ["[-1.2s]", " left", " car", " arrives"]
    p = _pieces(c, " 3.7 seconds")  # a number is its own piece (maybe split, never merged with a word)
    assert "".join(p[:-1]) == " 3.7" and p[-1] == " seconds"
    rare = "[-99.9s] ego waits"  # not in the corpus: still encodes, in several pieces, and round-trips
    assert len(c.encode("[-99.9s]")) > 1 and c.decode(c.encode(rare)) == rare


def test_specials_and_trajectory_tokens_atomic_roundtrip():
    c = _codec()
    text = render_driving("Stay stopped.", "left car waits; ego waits", [3, 15, 0])
    ids = c.encode(text)
    assert c.decode(ids) == text
    assert c.special[TRAJ_START] in ids and c.special[TRAJ_END] in ids and c.special[MEM_START] in ids
    traj = [i - c.traj_base for i in ids if c.traj_base <= i < c.traj_base + c.n_bins]
    assert traj == [3, 15, 0]
    assert c.traj_ids == list(range(c.traj_base, c.traj_base + 16))
    odd = "Memory:\n\n[-0.4s]  two  spaces; x=1+2 (ok)?"  # whitespace runs and rare punctuation survive
    assert c.decode(c.encode(odd)) == odd
