"""`morphlab session serve`: the browser session's app (`app.create_app`) under uvicorn.

Everything is checked before the server listens (protocol, sets and their movies, the database and its study,
jsPsych, the admin token), so a bad input is one line and exit status 2. The server listens on loopback unless
``--host`` says otherwise: on the internet it belongs behind a reverse proxy that terminates TLS (``--forwarded-
allow-ips`` names the proxy, whose X-Forwarded-For then is the client whose requests are counted).
"""

from __future__ import annotations

import socket
import sys
from pathlib import Path

from morphlab.errors import InputError
from morphlab.output import os_errors


def read_token(path: str | Path) -> str:
    """The admin token: the file's first line, stripped.

    Raises
    ------
    InputError
        For a missing, unreadable or folder path, or an empty token.
    """
    path = Path(path)
    if path.is_dir():
        raise InputError("--admin-token-file", None, f"expected a file with the token, found the folder {str(path)!r}")
    if not path.is_file():
        raise InputError("--admin-token-file", None, f"file not found: {str(path)!r}")
    with os_errors(path, "read the admin token"):
        raw = path.read_bytes()
    try:
        text = raw.decode("utf-8")
    except UnicodeDecodeError:
        raise InputError(path, None, "expected the admin token as UTF-8 text") from None
    token = (text.splitlines() or [""])[0].strip()
    if not token:
        raise InputError(path, None, "expected the admin token on the file's first line, found nothing")
    return token


def serve(
    protocol,
    stimuli,
    db,
    *,
    host: str = "127.0.0.1",
    port: int = 8000,
    npm=None,
    admin_token_file=None,
    test: bool = False,
    max_body: int | None = None,
    rate: int | None = None,
    forwarded_allow_ips: str | None = None,
) -> None:
    """Check everything, then serve the browser session until interrupted (Ctrl-C)."""
    import uvicorn

    from morphlab.experiment.web import app as webapp

    if not 1 <= port <= 65535:
        raise InputError("--port", None, f"expected a port from 1 to 65535, found {port}")
    token = read_token(admin_token_file) if admin_token_file is not None else None
    limits = {k: v for k, v in (("max_body", max_body), ("rate", rate)) if v is not None}
    for key, value in limits.items():
        if value < 1:
            raise InputError(f"--{key.replace('_', '-')}", None, f"expected a number >= 1, found {value}")
    application = webapp.create_app(protocol, stimuli, db, npm=npm, admin_token=token, test=test, **limits)
    study = application.state.study
    param = study.protocol.web.participant_param
    shown = f"[{host}]" if ":" in host else host
    print(
        f"morphlab session serve: {study.protocol.name!r}, {len(study.movies)} movies, database {study.db.path}; "
        f"participants open http://{shown}:{port}/?{param}=ID" + ("; admin at /admin/status" if token else ""),
        file=sys.stderr,
        flush=True,
    )
    config = uvicorn.Config(
        application,
        host=host,
        port=port,
        access_log=False,
        log_level="warning",
        proxy_headers=forwarded_allow_ips is not None,
        forwarded_allow_ips=forwarded_allow_ips,  # None: uvicorn's default
    )
    uvicorn.Server(config).run(sockets=[listen(host, port)])


def listen(host: str, port: int) -> socket.socket:
    """A listening socket on host:port, or InputError saying why not (in use, no such address)."""
    try:
        family = socket.getaddrinfo(host, port, type=socket.SOCK_STREAM)[0][0]
        sock = socket.socket(family, socket.SOCK_STREAM)
    except (OSError, UnicodeError) as exc:
        why = getattr(exc, "strerror", None) or exc
        raise InputError("--host", None, f"cannot listen on {host!r}: {why}") from None
    try:
        sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        sock.bind((host, port))
        sock.listen(128)
    except OSError as exc:
        sock.close()
        raise InputError("--port", None, f"cannot listen on {host}:{port}: {exc.strerror or exc}") from None
    return sock
