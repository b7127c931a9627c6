"""`forceskill backup OUT` and `forceskill restore IN`: the site's database (and media folder,
where the site has one) in one archive (services/backup)."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from forceskill.cli_options import add_database, settings_from


def _add_media(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "--media", type=Path, help="media folder (default: the site's, if its settings name one)"
    )


def add_backup_commands(commands: argparse._SubParsersAction) -> None:
    """Register `backup` and `restore` on the top-level sub-commands."""
    backup = commands.add_parser(
        "backup", help="archive the database (consistent while the server runs) and media"
    )
    backup.add_argument("out", type=Path, help="the archive to write (.tar.gz)")
    add_database(backup)
    _add_media(backup)
    backup.set_defaults(func=cmd_backup)
    restore = commands.add_parser("restore", help="restore an archive of `forceskill backup`")
    restore.add_argument("archive", type=Path, help="the archive to read")
    add_database(restore)
    _add_media(restore)
    restore.add_argument(
        "--replace", action="store_true", help="overwrite a database or media folder in use"
    )
    restore.set_defaults(func=cmd_restore)


def cmd_backup(args: argparse.Namespace) -> int:
    """Write the archive; exit 1 with the reason when it cannot be made."""
    from forceskill.services.backup.archive import create_backup, media_folder
    from forceskill.services.backup.database import BackupError

    settings = settings_from(args)
    try:
        manifest = create_backup(settings.database_url, args.out, args.media or
                                 media_folder(settings))  # fmt: skip
    except BackupError as exc:
        print(f"backup: {exc}", file=sys.stderr)
        return 1
    media = "with media" if manifest.media else "no media"
    print(f"wrote {args.out}: {manifest.database} at revision {manifest.revision}, {media}")
    return 0


def cmd_restore(args: argparse.Namespace) -> int:
    """Restore the archive into the configured database; exit 1 with the reason on refusal."""
    from forceskill.services.backup.archive import media_folder, restore_backup
    from forceskill.services.backup.database import BackupError

    settings = settings_from(args)
    try:
        manifest = restore_backup(args.archive, settings.database_url,
                                  args.media or media_folder(settings),
                                  replace=args.replace)  # fmt: skip
    except BackupError as exc:
        print(f"restore: {exc}", file=sys.stderr)
        return 1
    print(f"restored {args.archive} ({manifest.database}, made {manifest.created_at})")
    return 0
