"""Errors a user can cause (bad names, bad files): the CLI prints them as one line and exits 2."""


class MarmotError(Exception):
    """A problem with the user's input, stated in one line."""


class CorruptFile(MarmotError, ValueError):
    """A file that is not what it claims to be (truncated, changed, wrong types); the message names it."""


def one_line(exc: BaseException, limit: int = 200) -> str:
    """An exception's message on one line, cut to `limit` characters (library errors span lines)."""
    return " ".join(str(exc).split())[:limit]


def unknown(what: str, name: object, choices) -> MarmotError:
    """One-line error for a name that is not among the valid choices."""
    return MarmotError(f"unknown {what} {name!r}; valid: {', '.join(map(str, choices))}")
