"""Make and extend a keystore of Ed25519 identities for signed messages (docs/ros.md, "Security").

`activeclass keys init DIR` creates DIR (mode 0700) with a key pair for each standard identity:
simulator, classifier, recorder, bag_player and sensor; `activeclass keys add DIR NAME` adds
the identity NAME.  Each identity is DIR/NAME.key (private, mode 0600) and DIR/NAME.pub
(public); an existing key is never overwritten.  A node signs as its identity with
`-p keystore:=DIR` (`-p identity:=NAME` for another name than the node's); a host that only
verifies needs only the .pub files.
"""

from __future__ import annotations

import argparse


def add_arguments(p: argparse.ArgumentParser) -> None:
    sub = p.add_subparsers(dest="keys_command", required=True, metavar="ACTION")
    init = sub.add_parser("init", help="a keystore with the standard identities")
    init.add_argument("directory", help="the keystore directory (created)")
    add = sub.add_parser("add", help="add one identity to a keystore")
    add.add_argument("directory", help="the keystore directory")
    add.add_argument("name", help="the identity: a node name (letters, digits, underscores)")


def run(args: argparse.Namespace) -> int:
    from ..trust.keystore import STANDARD_IDENTITIES, add_identity, init_keystore

    if args.keys_command == "init":
        paths = init_keystore(args.directory)
        print(f"{args.directory}: {len(STANDARD_IDENTITIES)} identities ({', '.join(STANDARD_IDENTITIES)}), "
              f"{len(paths)} files; private keys mode 0600")
    else:
        private, public = add_identity(args.directory, args.name)
        print(f"{args.directory}: identity {args.name!r} added ({private.name}, mode 0600; {public.name})")
    return 0
