"""``dresscapture sessions``: list, show, annotate, discard, restore, export, recover sessions.

Example::

    $ dresscapture sessions list --store sessions --garment tight --kept --psi-min 120 --psi-max 150
    $ dresscapture sessions list --kind replay
    $ dresscapture sessions show 20250101T120000Z-3fa9c1
    $ dresscapture sessions annotate 20250101T120000Z-3fa9c1 --outcome success --effectiveness 93
    $ dresscapture sessions discard 20250101T120000Z-3fa9c1      # restore undoes it
    $ dresscapture sessions export 20250101T120000Z-3fa9c1 --out trial.parquet
    $ dresscapture sessions recover 20250101T120000Z-3fa9c1     # -> …-recovered.mcap, discards
    $ dresscapture sessions recover sessions/broken.mcap --out /tmp/salvaged.mcap
"""

from __future__ import annotations

import argparse
import datetime as dt
import json
import math
import sys
from typing import Any

from dresscapture.errors import SessionError
from dresscapture.geometry import KEYPOINT_NAMES
from dresscapture.session.annotations import OUTCOMES, load_annotation
from dresscapture.session.export import export_session
from dresscapture.session.index import SessionEntry, entry_as_dict
from dresscapture.session.records import Subject
from dresscapture.session.recover import recover_session
from dresscapture.session.store import SessionFilter, SessionStore, resolve_store
from dresscapture.session.summary import read_summary


def register(subparsers: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    """Add the ``sessions`` command and its sub-commands."""
    parser = subparsers.add_parser(
        "sessions",
        help="list, show, annotate, discard, restore, export and recover sessions",
        description=__doc__,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    commands = parser.add_subparsers(dest="sessions_command", metavar="SUBCOMMAND", required=True)

    def sub(name: str, help: str) -> argparse.ArgumentParser:
        p = commands.add_parser(name, help=help)
        p.add_argument(
            "--store", help="session store folder (default $DRESSCAPTURE_STORE or sessions/)"
        )
        return p

    p = sub("list", "list sessions (and name broken files)")
    p.add_argument(
        "--kind",
        choices=("demonstration", "replay"),
        help="only demonstrations (what trains a policy) or only replays of generated paths",
    )
    p.add_argument("--garment", choices=("tight", "loose"))
    kept = p.add_mutually_exclusive_group()
    kept.add_argument("--kept", dest="kept", action="store_const", const=True)
    kept.add_argument("--discarded", dest="kept", action="store_const", const=False)
    p.add_argument("--psi-min", type=float, metavar="DEG", help="smallest elbow angle, degrees")
    p.add_argument("--psi-max", type=float, metavar="DEG", help="largest elbow angle, degrees")
    p.add_argument(
        "--since", type=_moment, metavar="DATE", help="ISO date or time (UTC if no zone)"
    )
    p.add_argument(
        "--until", type=_moment, metavar="DATE", help="ISO date or time (UTC if no zone)"
    )
    p.add_argument("--json", action="store_true", help="print JSON lines instead of a table")
    p.set_defaults(func=_list)

    p = sub("show", "show one session's metadata, counters and annotation")
    p.add_argument("session", help="session id or file")
    p.set_defaults(func=_show)

    p = sub("annotate", "annotate a session (only the fields given change)")
    p.add_argument("session", help="session id or file")
    keep = p.add_mutually_exclusive_group()
    keep.add_argument("--keep", dest="kept", action="store_const", const=True)
    keep.add_argument("--discard", dest="kept", action="store_const", const=False)
    p.add_argument("--outcome", choices=OUTCOMES)
    p.add_argument("--effectiveness", type=float, metavar="PERCENT", help="e.g. 93 for 93 %%")
    p.add_argument("--measured", action="store_true", help="the effectiveness was measured")
    p.add_argument("--notes")
    p.add_argument("--by", default="", help="who annotates")
    p.set_defaults(func=_annotate)

    for name, help, func in (
        ("discard", "discard a session (reversible)", _discard),
        ("restore", "keep a discarded session again", _restore),
    ):
        p = sub(name, help)
        p.add_argument("session", help="session id or file")
        p.add_argument("--by", default="")
        p.set_defaults(func=func)

    p = sub("export", "write a session's samples as CSV or Parquet")
    p.add_argument("session", help="session id or file")
    p.add_argument("--out", required=True, help="output file (.csv or .parquet)")
    p.add_argument("--format", choices=("csv", "parquet"))
    p.set_defaults(func=_export)

    p = sub("recover", "rebuild a killed, cut or damaged session file")
    p.add_argument("session", help="session id or file of the damaged recording")
    p.add_argument(
        "--out",
        help="the new file to write (default <name>-recovered.mcap beside it, and the damaged "
        "file is then discarded: kept on disk, left out of training)",
    )
    p.add_argument("--by", default="", help="who recovers (with the default --out)")
    p.set_defaults(func=_recover)


def _moment(text: str) -> dt.datetime:
    try:
        moment = dt.datetime.fromisoformat(text)
    except ValueError as error:
        raise argparse.ArgumentTypeError(f"{text!r} is not an ISO date or time") from error
    return moment if moment.tzinfo else moment.replace(tzinfo=dt.UTC)


def _store(args: argparse.Namespace) -> SessionStore:
    return SessionStore(resolve_store(args.store))


def _deg(value: float | None) -> str:
    return "-" if value is None else f"{math.degrees(value):.1f}"


def _row(e: SessionEntry) -> list[str]:
    effectiveness = "-" if e.effectiveness is None else f"{100 * e.effectiveness:.0f}%"
    gap = "-" if e.max_gap is None else f"{e.max_gap * 1e3:.1f}"
    return [
        e.session_id,
        e.created_at[:19].replace("T", " "),
        e.trial_kind or "-",
        e.garment,
        _deg(e.psi),
        e.backend,
        f"{e.duration:.1f}" if e.duration is not None else "-",
        str(e.samples),
        "-" if e.dropped is None else str(e.dropped),
        gap,
        e.ended + (" (recovered)" if e.recovered else ""),
        "kept" if e.kept else "discarded",
        e.outcome or "-",
        effectiveness,
    ]


_HEADER = [
    "id",
    "created (UTC)",
    "kind",
    "garment",
    "psi°",
    "backend",
    "s",
    "samples",
    "dropped",
    "gap ms",
    "ended",
    "kept",
    "outcome",
    "effect.",
]


def _table(rows: list[list[str]]) -> str:
    widths = [max(len(r[i]) for r in [_HEADER, *rows]) for i in range(len(_HEADER))]
    return "\n".join(
        "  ".join(cell.ljust(w) for cell, w in zip(r, widths, strict=True)).rstrip()
        for r in [_HEADER, *rows]
    )


def _list(args: argparse.Namespace) -> int:
    store = _store(args)
    where = SessionFilter(
        kind=args.kind,
        garment=args.garment,
        kept=args.kept,
        psi_min=None if args.psi_min is None else math.radians(args.psi_min),
        psi_max=None if args.psi_max is None else math.radians(args.psi_max),
        since=args.since,
        until=args.until,
    )
    listing = store.list(where)
    if args.json:
        for entry in (*listing.sessions, *listing.broken):
            print(json.dumps(entry_as_dict(entry)))
        return 0
    print(_table([_row(e) for e in listing.sessions]) if listing.sessions else "no sessions match")
    if listing.broken:
        print(f"\n{len(listing.broken)} broken file(s) in {store.root}:", file=sys.stderr)
        for entry in listing.broken:
            print(f"  {entry.file}: {entry.broken}: {entry.problem}", file=sys.stderr)
            if entry.broken != "recording" and not entry.discarded:
                print(f"    fix: {store.repair_command(entry)}", file=sys.stderr)
    return 0


def _subject(subject: Subject) -> str:
    """``S07, forearm 26.0 cm, upper arm 30.0 cm`` — the fields that were given."""
    parts = [subject.id or "(no id)"]
    for label, value in (
        ("forearm", subject.forearm_length),
        ("upper arm", subject.upper_arm_length),
        ("upper-arm circumference", subject.upper_arm_circumference),
    ):
        if value is not None:
            parts.append(f"{label} {value * 100:.1f} cm")
    return ", ".join(parts)


def _show(args: argparse.Namespace) -> int:
    store = _store(args)
    path = store.path_of(args.session)
    summary = read_summary(path)
    annotation = load_annotation(path)
    entry = store.entry(path)
    lines: list[tuple[str, Any]] = [
        ("session", summary.session_id),
        ("file", path),
        ("created", summary.created_at.isoformat()),
        ("format", f"{summary.format_version} (dresscapture {summary.software_version})"),
        ("trial", summary.trial.kind),
        (
            "garment",
            f"{summary.trial.garment.kind}, armscye "
            f"{summary.trial.garment.armscye_circumference * 100:.1f} cm",
        ),
        ("subject", _subject(summary.trial.subject)),
        ("operator", summary.trial.operator or "-"),
        ("backend", ", ".join(f"{k}={v}" for k, v in summary.backend.items())),
        ("psi", f"{_deg(summary.psi)} deg"),
        (
            "ended",
            summary.ended.value
            + (f": {summary.stats.message}" if summary.stats and summary.stats.message else ""),
        ),
    ]
    if summary.keypoints is not None:
        for name in KEYPOINT_NAMES:
            kp = getattr(summary.keypoints, name)
            lines.append((name, f"{kp.position.round(4).tolist()} m ({kp.method})"))
    if summary.stats is not None:
        s = summary.stats
        lines += [
            ("samples", s.samples),
            (
                "dropped",
                f"{s.dropped} ({s.dropped_queue} queue overflow, {s.missing_cycles} missing)",
            ),
            ("max gap", f"{s.max_gap * 1e3:.2f} ms"),
            ("duration", f"{s.duration:.2f} s"),
            ("writer", f"{s.writer_cpu:.2f} s CPU"),
        ]
    if summary.recovery is not None:
        lines.append(("recovered", ", ".join(f"{k}={v}" for k, v in summary.recovery.items())))
    lines += [
        ("kept", entry.kept),
        ("outcome", annotation.outcome or "-"),
        (
            "effectiveness",
            "-"
            if annotation.effectiveness is None
            else f"{100 * annotation.effectiveness:.1f} % ({annotation.effectiveness_source})",
        ),
        ("notes", annotation.notes or "-"),
    ]
    for change in annotation.history:
        lines.append(
            ("history", f"{change.at} {change.field}: {change.old!r} -> {change.new!r} {change.by}")
        )
    lines += [(f"  {topic}", count) for topic, count in sorted(summary.message_counts.items())]
    width = max(len(k) for k, _ in lines)
    for key, value in lines:
        print(f"{key.ljust(width)}  {value}")
    return 0


def _annotate(args: argparse.Namespace) -> int:
    changes: dict[str, Any] = {}
    if args.kept is not None:
        changes["kept"] = args.kept
    if args.outcome is not None:
        changes["outcome"] = args.outcome
    if args.effectiveness is not None:
        changes["effectiveness"] = args.effectiveness / 100.0
        changes["effectiveness_source"] = "measured" if args.measured else "typed"
    if args.notes is not None:
        changes["notes"] = args.notes
    if not changes:
        raise SessionError(
            "nothing to annotate; give --keep/--discard, --outcome, --effectiveness or --notes"
        )
    annotation = _store(args).annotate(args.session, by=args.by, **changes)
    print(f"{args.session}: " + ", ".join(f"{k}={getattr(annotation, k)!r}" for k in changes))
    return 0


def _discard(args: argparse.Namespace) -> int:
    _store(args).discard(args.session, by=args.by)
    print(f"{args.session}: discarded (`dresscapture sessions restore {args.session}` undoes it)")
    return 0


def _restore(args: argparse.Namespace) -> int:
    _store(args).restore(args.session, by=args.by)
    print(f"{args.session}: kept")
    return 0


def _export(args: argparse.Namespace) -> int:
    path = _store(args).path_of(args.session)
    report = export_session(path, args.out, args.format)
    print(f"{path.name} -> {report.output}: {report.rows} rows x {report.columns} columns")
    return 0


def _recover(args: argparse.Namespace) -> int:
    store = _store(args)
    if args.out is None:
        report = store.recover(args.session, by=args.by)
        print(f"{report.source.name}: discarded; its data is in {report.output.name}")
    else:
        report = recover_session(store.path_of(args.session), args.out)
    print(report.summary_line())
    if report.corrupt:
        print(
            f"dresscapture sessions recover: {report.source.name} is corrupt; the output holds "
            "what could be salvaged",
            file=sys.stderr,
        )
        return 1
    return 0
