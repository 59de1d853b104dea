"""``ductpaint credentials init [--dir DIR] [--owner USER] [--force] [--json]``: the Zenoh secrets of a cell.

Writes, from the shipped template (``cli/zenoh-cell.json5``: user/password authentication, access control
that denies by default, ``operator`` may command, ``monitor`` may only watch):

- ``DIR/credentials/zenoh-users``: the user dictionary, one ``user:password`` line per user, with random
  passwords (:mod:`secrets`);
- ``DIR/credentials/operator`` and ``DIR/credentials/monitor``: one ``user:password`` line each, for
  ``ductpaint cmd --credentials`` (or ``~/.config/ductpaint/credentials``);
- ``DIR/zenoh-cell.json5``: the template with its dictionary path pointing at that dictionary; set
  ``zenoh.config_file`` in cell.yaml to it.

Every file is created with mode 0600 (never readable by others, not even for an instant) and, with
``--owner``, given to that user (the service user must read the dictionary and the config). Existing files
are kept unless ``--force`` (the old passwords then stop working).
"""

from __future__ import annotations

import argparse
import json
import os
import secrets
from pathlib import Path

from ductpaint.cli import UsageError, emit_json

TEMPLATE = Path(__file__).with_name("zenoh-cell.json5")  # package data: there in an installed ductpaint too
TEMPLATE_DICTIONARY = "/etc/ductpaint/credentials/zenoh-users"
USERS = ("operator", "monitor")
DEFAULT_DIR = "/etc/ductpaint"


def add_parser(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("credentials", help="write the Zenoh user dictionary and access-control configuration")
    csub = p.add_subparsers(dest="action", required=True, parser_class=type(p))
    init = csub.add_parser("init", help="random passwords for operator and monitor, the ACL config (mode 0600)")
    init.add_argument("--dir", default=DEFAULT_DIR, help=f"configuration folder ({DEFAULT_DIR})")
    init.add_argument("--template", default=str(TEMPLATE), help="Zenoh configuration template (the shipped one)")
    init.add_argument("--owner", metavar="USER", help="give the files to this user (e.g. ductpaint; needs root)")
    init.add_argument("--force", action="store_true", help="replace existing files (new passwords)")
    init.add_argument("--json", action="store_true", help="print one JSON object: the files written")
    init.set_defaults(func=run)


def _write_private(path: Path, text: str, force: bool, owner: tuple[int, int] | None) -> None:
    """Create ``path`` with mode 0600 from the start (a temporary file renamed over the old one with --force)."""
    tmp = path.with_name(f".{path.name}.tmp") if force else path
    flags = os.O_WRONLY | os.O_CREAT | os.O_EXCL | os.O_NOFOLLOW
    if force and tmp.exists():
        tmp.unlink()
    try:
        fd = os.open(tmp, flags, 0o600)
    except FileExistsError:
        raise UsageError(f"credentials init: {path} exists; --force replaces it (the old passwords then stop "
                         "working)") from None
    except OSError as exc:
        raise UsageError(f"credentials init: {path}: cannot create: {exc.strerror or exc}") from None
    try:
        os.fchmod(fd, 0o600)  # whatever the umask
        if owner is not None:
            os.fchown(fd, *owner)
        os.write(fd, text.encode("utf-8"))
        os.fsync(fd)
    finally:
        os.close(fd)
    if tmp != path:
        os.replace(tmp, path)


def run(args: argparse.Namespace) -> int:
    import zenoh

    root = Path(args.dir).expanduser().resolve()
    template = Path(args.template)
    try:
        text = template.read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as exc:
        raise UsageError(f"credentials init: template {template}: cannot read: {exc}") from None
    quoted = json.dumps(TEMPLATE_DICTIONARY)
    if text.count(quoted) != 1:
        raise UsageError(f"credentials init: template {template}: expected dictionary_file: {quoted} once")
    owner = None
    if args.owner:
        import pwd

        try:
            pw = pwd.getpwnam(args.owner)
        except KeyError:
            raise UsageError(f"credentials init: --owner {args.owner}: no such user") from None
        owner = (pw.pw_uid, pw.pw_gid)
    creds = root / "credentials"
    users_file, config_file = creds / "zenoh-users", root / "zenoh-cell.json5"
    targets = [users_file, config_file, *(creds / u for u in USERS)]
    if not args.force:
        for f in targets:
            if f.exists() or f.is_symlink():
                raise UsageError(f"credentials init: {f} exists; --force replaces it (the old passwords then stop "
                                 "working)")
    try:
        creds.mkdir(mode=0o700, parents=True, exist_ok=True)
        if owner is not None:
            os.chown(creds, *owner)
    except OSError as exc:
        raise UsageError(f"credentials init: {creds}: cannot create: {exc.strerror or exc}") from None
    passwords = {u: secrets.token_urlsafe(24) for u in USERS}  # letters, digits, '-' and '_': never a ':'
    config = text.replace(quoted, json.dumps(str(users_file)))
    try:
        zenoh.Config.from_json5(config)
    except zenoh.ZError as exc:
        raise UsageError(f"credentials init: template {template}: not a Zenoh configuration: {exc}") from None
    _write_private(users_file, "".join(f"{u}:{p}\n" for u, p in passwords.items()), args.force, owner)
    for u, p in passwords.items():
        _write_private(creds / u, f"{u}:{p}\n", args.force, owner)
    _write_private(config_file, config, args.force, owner)
    if args.json:
        emit_json({"ok": True, "config_file": str(config_file), "dictionary": str(users_file),
                   "credentials": {u: str(creds / u) for u in USERS}})
    else:
        print(f"wrote {users_file} (users {', '.join(USERS)}, random passwords), {config_file} and the "
              f"credentials files {', '.join(str(creds / u) for u in USERS)} (mode 0600)")
        print(f"next: set zenoh.config_file: {config_file} in cell.yaml; give each operator a copy of "
              f"{creds / 'operator'} as ~/.config/ductpaint/credentials (mode 0600)")
    return 0
