"""admemo: vision-language-action driving agents with language-based, in-episode memory (AD-Memo)."""

__version__ = "0.1.0"
