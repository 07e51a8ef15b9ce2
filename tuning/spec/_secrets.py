"""Database passwords never leave the process: every storage URL gw-tune stores, writes or prints
goes through `hide_password` (SQLAlchemy's rendering, the password as `***`); texts that may hold
one (a command line, an error message) through `hide_passwords`."""

from __future__ import annotations

import re
from collections.abc import Sequence

MASK = "***"
_URL = re.compile(r"[A-Za-z][A-Za-z0-9+.\-]*://")
"""Where a URL starts: its scheme."""
_USERINFO = re.compile(r"(://[^/?#@\s:]*):[^\s]*?@(?=[^@]*$)")
"""user:password@ of a URL SQLAlchemy cannot parse (up to its last `@`)."""
_QUERY_SECRETS = ("password", "passwd", "sslpassword")
"""libpq's and the drivers' connect arguments that a URL's query may carry."""


def hide_password(url: str) -> str:
    """`url` with its password, in the user part or the query, shown as `***`; a URL without one
    (or a file path) unchanged."""
    from sqlalchemy.engine import make_url
    from sqlalchemy.exc import ArgumentError

    if "://" not in url:
        return url
    try:
        parsed = make_url(url)
    except (ArgumentError, ValueError, TypeError):  # not SQLAlchemy's: mask user:password@ itself
        return _USERINFO.sub(rf"\1:{MASK}@", url)
    secrets = {k: MASK for k in parsed.query if k.lower() in _QUERY_SECRETS}
    if parsed.password is None and not secrets:
        return url
    if secrets:
        parsed = parsed.update_query_dict(secrets)
    # A password with an unencoded `@` parses as password and host: mask up to the last `@`.
    return _USERINFO.sub(rf"\1:{MASK}@", parsed.render_as_string(hide_password=True))


def hide_passwords(text: str) -> str:
    """`text` with the password of every URL in it hidden (a URL ends at white space or a
    quote)."""
    if "://" not in text:
        return text
    out, end = [], 0
    for match in _URL.finditer(text):
        if match.start() < end:
            continue
        stop = re.search(r"[\s'\"]", text[match.start():])
        stop_at = len(text) if stop is None else match.start() + stop.start()
        out += [text[end:match.start()], hide_password(text[match.start():stop_at])]
        end = stop_at
    return "".join([*out, text[end:]])


def hidden_argv(argv: Sequence[str]) -> list[str]:
    """A command line with every URL's password hidden: each argument on its own, whole (a
    password may hold spaces or quotes), so `--storage=URL` and `URL` alike."""
    hidden = []
    for arg in argv:
        match = _URL.search(arg)
        hidden.append(arg if match is None
                      else arg[:match.start()] + hide_password(arg[match.start():]))
    return hidden
