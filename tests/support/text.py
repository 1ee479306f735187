"""Hypothesis text without the codec table: what `st.text()` draws by default, found fast."""

from hypothesis import strategies as st

# Every code point UTF-8 encodes (all but the surrogates): the set `st.text()`'s default
# alphabet, `characters(codec="utf-8")`, draws from. That default makes Hypothesis build a table
# for the codec on its first use in a checkout, encoding each of the 1.1 M code points (5-8 s,
# within the first example's draw, so once the `too_slow` health check failed it under load),
# and caches it in .hypothesis/ only afterwards: a fresh clone paid it every run. Categories
# come from the Unicode table Hypothesis keeps anyway (built in 0.5 s).
UTF8_CHARACTERS = st.characters(exclude_categories=["Cs"])


def any_text(max_size: int) -> st.SearchStrategy[str]:
    """Any text of up to `max_size` code points that UTF-8 can encode."""
    return st.text(UTF8_CHARACTERS, max_size=max_size)
