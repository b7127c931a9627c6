"""The `forceskill` command: demo, serve, worker, db, import, analyse, reference, progression,
backup, restore, export, erase, user, bridge, emulate and robot."""

from __future__ import annotations

import argparse
import logging
import os
import sys
from collections.abc import Callable, Sequence

from forceskill.cli_backup import add_backup_commands
from forceskill.cli_export import add_export_commands
from forceskill.cli_governance import add_governance_commands
from forceskill.cli_options import add_database, settings_from
from forceskill.cli_progression import add_progression_command
from forceskill.cli_reference import add_reference_commands
from forceskill.settings import Settings

log = logging.getLogger("forceskill")


def _prepare(settings: Settings) -> None:
    from forceskill.storage.migrate import upgrade

    upgrade(settings.database_url)


MAX_WORKERS = 32
"""Most API processes one `forceskill serve` starts."""


def _workers(value: str) -> int:
    """The --workers count, 1..MAX_WORKERS."""
    try:
        workers = int(value)
    except ValueError:
        workers = 0
    if not 1 <= workers <= MAX_WORKERS:
        raise argparse.ArgumentTypeError(f"must be a whole number from 1 to {MAX_WORKERS}")
    return workers


def scale_out_problem(settings: Settings, workers: int) -> str | None:
    """Why ``workers`` API processes cannot share this configuration (None when they can)."""
    if workers == 1:
        return None
    missing = []
    if not settings.database_url.startswith("postgresql"):
        missing.append("PostgreSQL (FORCESKILL_DATABASE_URL=postgresql+psycopg://...)")
    if settings.broker_url is None:
        missing.append("Redis (FORCESKILL_BROKER_URL=redis://...)")
    if not missing:
        return None
    return (
        f"--workers {workers} needs {' and '.join(missing)}: without them each process would "
        "keep its own live hub and login limiter (see docs/deployment.md)"
    )


def _serve(settings: Settings, workers: int = 1) -> None:
    import uvicorn

    from forceskill.api.app import create_app
    from forceskill.services.ingest.bridge import MAX_MESSAGE_BYTES
    from forceskill.services.ingest.live import favour_live_threads

    favour_live_threads()

    options = {
        "host": settings.host,
        "port": settings.port,
        "log_level": "info",
        "ws_max_size": MAX_MESSAGE_BYTES,  # WebSocket messages beyond it are refused (1009)
        # X-Forwarded-* only from FORCESKILL_TRUSTED_PROXIES (uvicorn trusts 127.0.0.1 otherwise)
        "proxy_headers": bool(settings.trusted_proxy_list()),
        "forwarded_allow_ips": settings.trusted_proxy_list(),
    }
    print(f"forceskill is serving on http://{settings.host}:{settings.port}", flush=True)
    if workers == 1:
        uvicorn.run(create_app(settings), **options)
        return
    settings.resolved_secret_key()  # a local key file exists before the workers read it
    # each worker builds its app from the environment: the command line's overrides go there
    os.environ.update(
        FORCESKILL_DATABASE_URL=settings.database_url,
        FORCESKILL_HOST=settings.host,
        FORCESKILL_PORT=str(settings.port),
    )
    uvicorn.run("forceskill.api.app:app_from_environment", factory=True, workers=workers, **options)


def cmd_demo(args: argparse.Namespace) -> int:
    """Migrate, import the reference cohort, create the demo accounts, then serve."""
    from forceskill.services.demo import ensure_demo
    from forceskill.storage.engine import make_engine, make_session_factory, transaction

    settings = settings_from(args)
    _prepare(settings)
    factory = make_session_factory(make_engine(settings.database_url))
    with transaction(factory) as session:
        setup = ensure_demo(session, settings.reference_force_n)
    with transaction(factory) as session:
        _fit_pending(session)
    print(f"database: {settings.database_url}")
    if setup.trials_added:
        print(f"imported {setup.trials_added} reference trials")
    if setup.new_passwords:
        print("demo accounts (passwords are shown this once):")
        for email, password in setup.new_passwords.items():
            print(f"  {email:32s} {password}")
    else:
        print("demo accounts exist already; reset a password with `forceskill user password EMAIL`")
    _serve(settings)
    return 0


def _fit_pending(session) -> None:  # type: ignore[no-untyped-def]
    """Build the reference model and fit unfitted trials, showing progress on stderr."""
    from forceskill.services.assessment.fitting import active_reference, fit_unfitted

    print("building the reference model from the built-in cohort ...", file=sys.stderr)
    active_reference(session)

    def progress(done: int, total: int, label: str) -> None:
        print(f"\rfitting trials {done}/{total} ({label})   ", end="", file=sys.stderr)

    if fit_unfitted(session, progress):
        print(file=sys.stderr)


def cmd_analyse(args: argparse.Namespace) -> int:
    """Fit the reference cohort or one trial's CSV and print the results as JSON."""
    import json

    from forceskill import reference_data
    from forceskill.analysis import pipeline
    from forceskill.services.assessment.fitting import shipped_reference
    from forceskill.services.assessment.reference_files import read_model
    from forceskill.services.catalog.profiles import parse_profiles_csv
    from forceskill.services.errors import InvalidInput

    if args.reference == (args.profiles is not None):
        print("give either --reference or a PROFILES.csv", file=sys.stderr)
        return 2
    if args.reference:
        result: object = pipeline.reference_report(reference_data.load_trials())
    else:
        try:
            text = open(args.profiles, encoding="utf-8").read()  # noqa: SIM115
            upload = parse_profiles_csv(text, "newton")
            analysis = pipeline.analyse_trial(
                upload.profiles,
                read_model(args.reference_model) if args.reference_model else shipped_reference(),
                dt=1.0 / args.sample_rate,
                force_scale=args.reference_force,
            )
        except (OSError, InvalidInput, ValueError) as exc:
            print(
                f"cannot analyse {args.profiles}: {getattr(exc, 'message', exc)}", file=sys.stderr
            )
            return 1
        result = analysis.to_dict()
    if args.json:
        print(json.dumps(result, indent=2))
    else:
        for row in result if isinstance(result, list) else [result]:
            label = row.get("label", args.profiles)
            features = ", ".join(f"{k} {v:+.2f}" for k, v in row["features"].items())
            print(f"{label}: {features}")
    return 0


def cmd_serve(args: argparse.Namespace) -> int:
    settings = settings_from(args)
    if problem := scale_out_problem(settings, args.workers):
        print(f"forceskill serve: {problem}", file=sys.stderr)
        return 2
    if settings.database_url.startswith("sqlite"):
        _prepare(settings)
    _serve(settings, args.workers)
    return 0


MAX_JOB_THREADS = 16


def _job_threads(value: str) -> int:
    """The worker --threads count, 1..MAX_JOB_THREADS."""
    threads = int(value) if value.isdigit() else 0
    if not 1 <= threads <= MAX_JOB_THREADS:
        raise argparse.ArgumentTypeError(f"must be a whole number from 1 to {MAX_JOB_THREADS}")
    return threads


def cmd_worker(args: argparse.Namespace) -> int:
    """Run jobs (fits, simulations) from the broker: the scale-out job worker."""
    settings = settings_from(args)
    if settings.broker_url is None:
        print(
            "forceskill worker: FORCESKILL_BROKER_URL is not set; without a broker "
            "`forceskill serve` runs the jobs in its own process, no worker is needed",
            file=sys.stderr,
        )
        return 2
    from forceskill.services.jobs.dramatiq_queue import serve_jobs

    serve_jobs(settings, args.threads)
    return 0


def cmd_db(args: argparse.Namespace) -> int:
    from forceskill.storage.migrate import current, upgrade

    settings = settings_from(args)
    if args.action == "upgrade":
        upgrade(settings.database_url)
    print(f"database at revision {current(settings.database_url)}")
    return 0


def cmd_import(args: argparse.Namespace) -> int:
    from forceskill.services.assessment.reference_cohort import import_reference
    from forceskill.storage.engine import make_engine, make_session_factory, transaction

    settings = settings_from(args)
    _prepare(settings)
    with transaction(make_session_factory(make_engine(settings.database_url))) as session:
        summary = import_reference(session, None, settings.reference_force_n)
    print(f"reference cohort: {summary.trials_added} trials, {summary.ratings_added} ratings added")
    return 0


def cmd_user_password(args: argparse.Namespace) -> int:
    from sqlalchemy import select

    from forceskill.services.accounts.security import new_password
    from forceskill.services.accounts.users import update_user
    from forceskill.storage.engine import make_engine, make_session_factory, transaction
    from forceskill.storage.models import User

    settings = settings_from(args)
    with transaction(make_session_factory(make_engine(settings.database_url))) as session:
        user = session.scalar(select(User).where(User.email == args.email.lower()))
        if user is None:
            print(f"no user with email {args.email}", file=sys.stderr)
            return 1
        password = new_password()
        update_user(session, user, user.id, password=password)
    print(f"new password for {args.email} (shown this once): {password}")
    return 0


def cmd_bridge(args: argparse.Namespace) -> int:
    """Stream a local scalpel to a server until Ctrl-C (unacknowledged batches are resent)."""
    from forceskill.bridge import BridgeClient, BridgeError, BridgeOptionsError, recording_trial
    from forceskill.instrument.protocol import Protocol

    try:
        trial_id = args.trial or recording_trial(args.server, args.token)
        client = BridgeClient(
            port=args.port,
            server=args.server,
            token=args.token,
            trial_id=trial_id,
            protocol=None if args.protocol == "auto" else Protocol(args.protocol),
            stream_id=args.stream_id,
            batch_samples=args.batch_samples,
            nominal_rate_hz=args.rate,
        )
        print(f"bridging {args.port} -> {client.url} (trial {trial_id}, {client.stream_id})")
        stats = client.run(duration=args.duration)
    except (BridgeError, BridgeOptionsError, ConnectionError) as exc:
        print(f"bridge: {exc}", file=sys.stderr)
        return 1
    print(
        f"read {stats.samples_read} samples; {stats.acked_samples} acknowledged; "
        f"{stats.unacked_at_exit} batches unacknowledged; {stats.resent} resent; "
        f"{stats.failovers} failovers"
    )
    return 0 if stats.unacked_at_exit == 0 else 1


def cmd_emulate(args: argparse.Namespace) -> int:
    """Build and run scalpel-emu; print its pseudo-terminal path; run until Ctrl-C."""
    import contextlib
    from pathlib import Path

    from forceskill.instrument.emulator import EmulatorError, EmulatorOptions, run_emulator

    try:
        options = EmulatorOptions(
            protocol=args.protocol,
            rate_hz=args.rate,
            script=Path(args.script) if args.script else None,
            trial=args.trial,
            force_scale=args.force_scale,
            script_rate_hz=args.script_rate,
            incisions=args.incisions,
            pause_s=args.pause,
            speed=args.speed,
            seed=args.seed,
            link=Path(args.link) if args.link else None,
            garbage_rate=args.garbage_rate,
            corrupt_rate=args.corrupt_rate,
        )
        with run_emulator(options) as emulator:
            print(emulator.path, flush=True)
            with contextlib.suppress(KeyboardInterrupt):
                emulator.process.wait()
    except (EmulatorError, ValueError) as exc:
        print(f"emulate: {exc}", file=sys.stderr)
        return 1
    return 0


def cmd_robot_dmp(args: argparse.Namespace) -> int:
    """Fit the non-holonomic DMP to DEMO.csv, roll out once, print the summary."""
    import json

    from forceskill.services.errors import InvalidInput
    from forceskill.services.robot.dmp import run_dmp_file

    try:
        summary = run_dmp_file(args.demo, args.constraint, args.optimise)
    except InvalidInput as exc:
        print(f"robot dmp: {exc.message}", file=sys.stderr)
        return 1
    if args.json:
        print(json.dumps(summary, indent=2))
    else:
        print(
            f"{summary['mode']} rollout of {summary['samples']} samples: position RMSE "
            f"{summary['position_rmse']:.3g} m, max |c^T p_dot| "
            f"{summary['max_constraint_residual']:.3g} m/s, {summary['rollout_seconds']:.3f} s"
        )
    return 0


def cmd_robot_study(args: argparse.Namespace) -> int:
    """Run a rho study against the SIMULATED phantom in memory and print the best rho."""
    import json

    from forceskill.services.assessment.fitting import shipped_reference
    from forceskill.services.errors import InvalidInput
    from forceskill.services.robot.objectives import expert_codes
    from forceskill.services.robot.studies import offline_study

    if not args.simulated:
        print(
            "robot study: only --simulated studies run here; a robot uses the REST API "
            "(/api/v1/robot/studies, ask and tell)",
            file=sys.stderr,
        )
        return 2
    reference = shipped_reference()
    if args.objective == "expert":
        runs = [
            ("expert", code) for code in ([args.expert] if args.expert else expert_codes(reference))
        ]
    else:
        runs = [("feature", args.objective)]
    try:
        results = [
            offline_study(
                kind,
                target,
                iterations=args.iterations,
                seed=args.seed,
                phantom_seeds=args.phantom_seeds,
                reference=reference,
                settings_mode=args.settings,
            )
            for kind, target in runs
        ]
    except InvalidInput as exc:
        print(f"robot study: {exc.message}", file=sys.stderr)
        return 1
    if args.json:
        print(json.dumps(results if len(results) > 1 else results[0], indent=2))
        return 0
    print(results[0]["label"])
    for result in results:
        for o in result["observations"]:
            print(
                f"  {result['target']} #{o['iteration']}: rho {o['rho']:.2f} -> {o['value']:+.3f}"
            )
        print(
            f"{result['target']}: best rho {result['best_rho']:.2f} ({result['best_value']:+.3f})"
        )
    return 0


def cmd_robot_phantom_report(args: argparse.Namespace) -> int:
    """Print the SIMULATED phantom's rho -> feature r values and optima beside the thesis'."""
    import json

    from forceskill.services.assessment.fitting import shipped_reference
    from forceskill.services.errors import InvalidInput
    from forceskill.services.robot.objectives import modes_of
    from forceskill.services.robot.phantom_report import phantom_report, report_grid

    modes = modes_of(args.settings)
    try:
        report_grid(args.size, args.rhos, args.seeds)  # refuse before the reference is built
        report = phantom_report(
            shipped_reference(),
            settings_modes=modes,
            size=args.size,
            rho_points=args.rhos,
            seeds=args.seeds,
        )
    except InvalidInput as exc:
        print(f"robot phantom-report: {exc.message}", file=sys.stderr)
        return 1
    if args.json:
        print(json.dumps(report, indent=2))
        return 0
    print(report["label"])
    for mode, result in report["modes"].items():
        print(f"{mode} settings, {result['trials']} simulated trials:")
        level = round(100 * result["interval_level"])
        for name, feature in result["features"].items():
            thesis = feature["thesis_r"]
            published = "not significant" if thesis is None else f"{thesis:+.2f}"
            interval = feature["r_interval"]
            spread = f" [{interval[0]:+.2f}, {interval[1]:+.2f}]" if interval else ""
            print(
                f"  {name:<12} r {feature['r']:+.2f}{spread} (p {feature['p']:.1e}); "
                f"thesis {published}"
            )
        for expert, optimum in result["experts"].items():
            print(f"  expert {expert}: optimum rho {optimum['optimum_rho']:.1f}")
        support = result["check_support"]
        failed = [f"{n} ({support[n]:.0%})" for n, ok in result["checks"].items() if not ok]
        print(
            "  not reproduced (share of seed resamples in which it holds): "
            + (", ".join(failed) or "none")
        )
        print(f"  [r intervals: {level} % over resamples of the phantom seeds]")
    return 0


def _add_server(parser: argparse.ArgumentParser) -> None:
    add_database(parser)
    parser.add_argument("--host", help="address to listen on (default 127.0.0.1)")
    parser.add_argument("--port", type=int, help="port to listen on (default 8000)")


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="forceskill", description=__doc__)
    commands = parser.add_subparsers(dest="command", required=True)

    demo = commands.add_parser("demo", help="set up the demo site and serve it")
    _add_server(demo)
    demo.set_defaults(func=cmd_demo)

    serve = commands.add_parser("serve", help="serve the dashboard and the REST API")
    _add_server(serve)
    serve.add_argument(
        "--workers",
        type=_workers,
        default=1,
        help=f"API processes, 1-{MAX_WORKERS} (more than 1 needs PostgreSQL and "
        "FORCESKILL_BROKER_URL)",
    )
    serve.set_defaults(func=cmd_serve)

    worker = commands.add_parser("worker", help="run jobs from FORCESKILL_BROKER_URL (scale-out)")
    add_database(worker)
    worker.add_argument(
        "--threads",
        type=_job_threads,
        default=2,
        help=f"jobs run at once, 1-{MAX_JOB_THREADS} (default 2)",
    )
    worker.set_defaults(func=cmd_worker)

    db = commands.add_parser("db", help="database schema")
    db.add_argument("action", choices=["upgrade", "current"])
    add_database(db)
    db.set_defaults(func=cmd_db)

    imp = commands.add_parser("import", help="import data")
    imp.add_argument("what", choices=["reference"], help="'reference': the built-in cohort")
    add_database(imp)
    imp.set_defaults(func=cmd_import)

    analyse = commands.add_parser("analyse", help="fit the force model and print features")
    analyse.add_argument("profiles", nargs="?", help="CSV with columns incision, sample, force")
    analyse.add_argument("--reference", action="store_true", help="every reference trial")
    analyse.add_argument("--json", action="store_true", help="print JSON")
    analyse.add_argument("--sample-rate", type=float, default=30.0, help="Hz (default 30)")
    analyse.add_argument(
        "--reference-force",
        type=float,
        default=1.0,
        help="force (in the CSV's unit) that normalises it to the reference cohort (default 1)",
    )
    analyse.add_argument(
        "--reference-model", help="REF.json from `forceskill reference build` (default: shipped)"
    )
    analyse.set_defaults(func=cmd_analyse)
    add_reference_commands(commands)
    add_progression_command(commands)
    add_backup_commands(commands)
    add_export_commands(commands)
    add_governance_commands(commands)

    user = commands.add_parser("user", help="accounts")
    user.add_argument("action", choices=["password"], help="'password': set a new random one")
    user.add_argument("email")
    add_database(user)
    user.set_defaults(func=cmd_user_password)
    bridge = commands.add_parser("bridge", help="stream a local scalpel to a server")
    bridge.add_argument("--port", required=True, help="serial device, e.g. /dev/ttyACM0")
    bridge.add_argument(
        "--server",
        required=True,
        help="server URL, e.g. http://host:8000; or up to 8, comma-separated, to fail over",
    )
    bridge.add_argument("--token", required=True, help="API token with the 'ingest' scope")
    bridge.add_argument("--trial", type=int, help="trial id (default: newest recording trial)")
    bridge.add_argument("--protocol", choices=["auto", "framed", "text"], default="auto")
    bridge.add_argument("--stream-id", help="continue an earlier stream")
    bridge.add_argument(
        "--batch-samples",
        type=int,
        default=250,
        help="most samples per batch (1-10,000); a batch is also sealed once its first sample "
        "is 10 ms old, which decides at a scalpel's rates (docs/architecture.md)",
    )
    bridge.add_argument("--rate", type=float, default=30.0, help="nominal sample rate, Hz")
    bridge.add_argument("--duration", type=float, help="stop after this many seconds")
    bridge.set_defaults(func=cmd_bridge)

    emulate = commands.add_parser("emulate", help="run the scalpel emulator on a pseudo-terminal")
    emulate.add_argument("--protocol", choices=["framed", "text"], default="framed")
    emulate.add_argument("--rate", type=int, default=30, help="sample rate, Hz (1-2000)")
    emulate.add_argument("--script", help="CSV force script: incision, sample, force [N]")
    emulate.add_argument("--trial", help="keep only this trial of the script")
    emulate.add_argument("--force-scale", type=float, default=1.0, help="multiply script forces")
    emulate.add_argument("--script-rate", type=float, default=30.0, help="script sample rate, Hz")
    emulate.add_argument("--incisions", type=int, default=12, help="synthetic trial size")
    emulate.add_argument("--pause", type=float, default=2.0, help="rest between incisions, s")
    emulate.add_argument(
        "--speed", type=float, default=1.0, help="times faster than real time (1-20)"
    )
    emulate.add_argument("--seed", type=int, default=1)
    emulate.add_argument("--link", help="keep a symlink at this path to the current pty")
    emulate.add_argument("--garbage-rate", type=float, default=0.0)
    emulate.add_argument("--corrupt-rate", type=float, default=0.0)
    emulate.set_defaults(func=cmd_emulate)
    robot = commands.add_parser("robot", help="robot learning: DMP rollouts, rho studies")
    robot_commands = robot.add_subparsers(dest="robot_command", required=True)
    dmp = robot_commands.add_parser("dmp", help="fit a DMP to DEMO.csv and summarise a rollout")
    dmp.add_argument("demo", help="CSV with columns t, x, y, z, qx, qy, qz, qw (s, m)")
    dmp.add_argument("--constraint", choices=["nonholonomic"], help="no lateral blade motion")
    dmp.add_argument("--optimise", action="store_true", help="adjust orientation: f_con = 0")
    dmp.add_argument("--json", action="store_true", help="print JSON")
    dmp.set_defaults(func=cmd_robot_dmp)
    study = robot_commands.add_parser("study", help="Bayesian optimisation of rho (sawing)")
    study.add_argument("--simulated", action="store_true", help="cut with the SIMULATED phantom")
    study.add_argument(
        "--objective",
        choices=["smoothness", "amplitude", "consistency", "energy", "confidence", "expert"],
        default="smoothness",
    )
    study.add_argument("--expert", help="expert code for --objective expert (default: each)")
    study.add_argument("--iterations", type=int, default=6)
    study.add_argument("--seed", type=int, default=0, help="seed of the initial design")
    study.add_argument("--phantom-seeds", type=int, default=3, help="trials per evaluation")
    study.add_argument(
        "--settings",
        choices=["forceskill", "thesis"],
        default="forceskill",
        help="thesis: start at rho 1, epsilon 2 raw, thesis generator (docs/reproduction.md)",
    )
    study.add_argument("--json", action="store_true", help="print JSON")
    study.set_defaults(func=cmd_robot_study)
    report = robot_commands.add_parser(
        "phantom-report", help="SIMULATED phantom's rho -> feature r and optima vs the thesis"
    )
    report.add_argument(
        "--size",
        choices=["small", "full"],
        default="small",
        help="small: 7 rhos x 3 phantom seeds (5-15 s); full: 13 rhos x 20 (15-45 s)",
    )
    report.add_argument("--rhos", type=int, help="rho grid points over [1, 7] (3-25)")
    report.add_argument("--seeds", type=int, help="phantom seeds per rho (1-20)")
    report.add_argument("--settings", choices=["forceskill", "thesis", "both"], default="both")
    report.add_argument("--json", action="store_true", help="print JSON")
    report.set_defaults(func=cmd_robot_phantom_report)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    logging.basicConfig(level=logging.INFO, format="%(levelname)s %(name)s: %(message)s")
    logging.getLogger("alembic").setLevel(logging.WARNING)
    args = build_parser().parse_args(argv)
    func: Callable[[argparse.Namespace], int] = args.func
    return func(args)


if __name__ == "__main__":
    sys.exit(main())
