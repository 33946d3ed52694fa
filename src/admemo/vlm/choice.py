"""The option letter of a free-text multiple-choice reply (:func:`extract_letter`), for any endpoint's reply: the
portability answerers and the data filters read VLM replies with the same rule.
"""

from __future__ import annotations

import re

_KEYWORD = re.compile(r"(?i:answer|option|choice)\s*(?i:is|:)?\s*[:\-]?\s*\(?\**([A-Z])\b")
_LEADING = re.compile(r"^[\s*(\[]*([A-Z])(?:[).:,\]*]|$)")
_STANDALONE = re.compile(r"(?<![A-Za-z'])([A-Z])(?![A-Za-z'])")


def extract_letter(text: str, n_options: int) -> str | None:
    """The option letter in a free-text reply, or None. The rule (the common MCQ-benchmark regex rule):

    1. the **last** "answer / option / choice [is|:] X" (case-insensitive keyword, X a capital letter:
       "the answer is a car" is no answer);
    2. else a reply that **starts** with a valid letter followed by punctuation or nothing: "B", "B.",
       "(B)", "B) ...", "**B**" (not "A or B");
    3. else the letter if exactly one distinct valid standalone capital letter occurs in the reply;
    4. else None. A letter beyond the options (``n_options``) is no answer (None).
    """
    if not isinstance(text, str):
        return None
    valid = {chr(ord("A") + i) for i in range(n_options)}
    m = _KEYWORD.findall(text)
    if m:
        c = m[-1]
        return c if c in valid else None
    m = _LEADING.match(text.strip())
    if m and m.group(1) in valid:
        return m.group(1)
    found = {c for c in _STANDALONE.findall(text) if c in valid and c != "I"}  # "I" the pronoun
    return found.pop() if len(found) == 1 else None
