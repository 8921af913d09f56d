"""What every command of the ``axbycz`` CLI shares: exit codes, the usage error, output guards,
the result document, the report and the progress line (the commands: axbycz.cli and
axbycz.cli.images)."""
from __future__ import annotations

import os
import sys
import time

EXIT_OK, EXIT_INPUT, EXIT_DEGENERATE, EXIT_NO_CONVERGENCE, EXIT_IMPLAUSIBLE = 0, 2, 3, 4, 5
#: Ctrl-C: the shell's code for SIGINT (128 + 2); outputs are written atomically, so none is partial.
EXIT_INTERRUPTED = 130
#: A call running longer than this (s) says so on stderr, then every PROGRESS_EVERY seconds.
PROGRESS_AFTER, PROGRESS_EVERY = 2.0, 5.0


class progress:
    """Context manager: while the block runs longer than PROGRESS_AFTER seconds, a line on stderr
    every PROGRESS_EVERY seconds saying what runs, how far (``update(done, total)``, e.g. from
    detect's ``progress``) and for how long (nothing with ``quiet``)."""

    def __init__(self, what: str, quiet: bool = False):
        import threading
        self.what, self.quiet, self.count = what, quiet, ""
        self.stop = threading.Event()
        self.thread = threading.Thread(target=self._run, daemon=True)

    def _run(self) -> None:
        t0 = time.perf_counter()
        wait = PROGRESS_AFTER
        while not self.stop.wait(wait):
            print(f"axbycz: {self.what}{self.count}: {time.perf_counter() - t0:.0f} s", file=sys.stderr, flush=True)
            wait = PROGRESS_EVERY

    def update(self, done: int, total: int) -> None:
        self.count = f" {done}/{total}"

    def __enter__(self):
        if not self.quiet:
            self.thread.start()
        return self

    def __exit__(self, *exc) -> None:
        self.stop.set()
        if self.thread.is_alive():
            self.thread.join()


class UsageError(ValueError):
    """Bad command-line values (exit code 2)."""


class CommandError(Exception):
    """A refusal restated in the command's own words (with what it knows of the file: lines,
    flags): the exit code of the library's error it restates and the message to print."""

    def __init__(self, code: int, message: str):
        super().__init__(message)
        self.code = code


def exit_code(exc: BaseException) -> int:
    """The exit code of a library error: 3 degenerate, 5 implausible, 2 other bad input."""
    from axbycz.errors import DegenerateDataError, ImplausibleDataError
    if isinstance(exc, DegenerateDataError):
        return EXIT_DEGENERATE
    if isinstance(exc, ImplausibleDataError):
        return EXIT_IMPLAUSIBLE
    return EXIT_INPUT


def message_of(exc: BaseException) -> str:
    """An error's message in the command line's words: a Finding (axbycz.findings) rendered with
    flags, any other message as it is."""
    from axbycz.findings import Finding
    if exc.args and isinstance(exc.args[0], Finding):
        return exc.args[0].words("cli")
    return str(exc)


def same_file(a: str, b: str) -> bool:
    """The two paths name one file: the same after resolving links, or (existing) the same
    inode (hard links)."""
    if os.path.realpath(a) == os.path.realpath(b):
        return True
    try:
        return os.path.exists(a) and os.path.exists(b) and os.path.samefile(a, b)
    except OSError:
        return False


#: The extensions each kind of output may have (a mismatch is refused, never written).
OUTPUT_EXTENSIONS = {"result": (".json", ".yaml", ".yml"), "plot": (".png", ".pdf", ".svg"),
                     "data": (".csv", ".json"), "table": (".csv",), "page": (".html", ".htm")}


def guard_outputs(outputs: dict, inputs) -> None:
    """Before any work: every output (option -> (path, kind)) differs from every input and from
    the other outputs (links and hard links resolved), has an extension of its kind, is not a
    truth file (``*.truth.json``: simulate's alone) and lies in a writable folder."""
    named = [(opt, p, kind) for opt, (p, kind) in outputs.items() if p and p != "-"]
    for k, (opt, path, kind) in enumerate(named):
        for i in inputs:
            if i and same_file(i, path):
                raise UsageError(f"{opt} {path}: that file is an input; the output must be another file")
        for opt2, path2, _ in named[:k]:
            if same_file(path, path2):
                raise UsageError(f"{opt} {path}: the same file as {opt2}; give each output its own file")
        ext = os.path.splitext(path)[1].lower()
        allowed = OUTPUT_EXTENSIONS.get(kind)
        if allowed and ext not in allowed:
            raise UsageError(f"{opt} {path}: a {kind} file ends with {' or '.join(allowed)}, not {ext or 'nothing'}")
        if kind != "truth" and path.lower().endswith(".truth.json"):
            raise UsageError(f"{opt} {path}: a name for a truth file (simulate writes them); choose another")
        if os.path.isdir(path):
            raise UsageError(f"{opt} {path}: is a folder; give a file name")
        folder = os.path.dirname(os.path.abspath(path))
        if not os.path.isdir(folder) or not os.access(folder, os.W_OK):
            raise UsageError(f"{folder}: not a writable folder for {path}")


def check_outputs(args, inputs) -> str:
    """Everything the outputs need, before the solve: guard_outputs, the format and the
    extension agreeing, PyYAML for YAML, matplotlib for --plot.  Returns the result format."""
    by_ext = None
    if args.out and args.out != "-":
        ext = os.path.splitext(args.out)[1].lower()
        by_ext = "yaml" if ext in (".yaml", ".yml") else ("json" if ext == ".json" else None)
    if args.format and by_ext and args.format != by_ext:
        raise UsageError(f"--format {args.format} with --out {args.out}: the extension says {by_ext}")
    fmt = args.format or by_ext or "json"
    guard_outputs({"--out": (args.out, "result"), "--plot": (getattr(args, "plot", None), "plot"),
                   "--report": (getattr(args, "report", None), "page")}, inputs)
    if fmt == "yaml":
        from axbycz.io.result_files import yaml_module
        yaml_module()
    if getattr(args, "plot", None):
        from axbycz.report.plots import require_matplotlib
        require_matplotlib()
    return fmt


def emit_result(args, data: dict, fmt: str, out) -> None:
    """The result document: to --out (atomically), or to stdout for --out - or --format alone."""
    from axbycz.io.result_files import dumps_result, save_result
    if args.out and args.out != "-":
        save_result(args.out, data, fmt)
        if not args.quiet:
            print(f"\nresult written to {args.out} ({fmt})", file=out)
    elif args.out == "-" or args.format:
        sys.stdout.write(dumps_result(data, fmt))


def write_page(args, data: dict, poses: dict | None, out, corners: dict | None = None, result=None) -> None:
    """With --report: the result ``data`` as an HTML page (axbycz.report.html_report), written
    atomically after the result file; the findings of ``result`` in the command line's words
    (flags, not keyword arguments)."""
    if not getattr(args, "report", None):
        return
    from axbycz.findings import in_words
    from axbycz.io.pose_files import write_atomic
    from axbycz.report.html_report import html_report
    if result is not None:
        data = dict(data, warnings=[in_words(w, "cli") for w in result.warnings],
                    notes=[in_words(n, "cli") for n in result.notes])
        if (data.get("verdict") or {}).get("first_warning") and result.warnings:
            data["verdict"] = dict(data["verdict"], first_warning=in_words(result.warnings[0], "cli"))
    write_atomic(args.report, html_report(data, poses, corners=corners))
    if not args.quiet:
        print(f"HTML report written to {args.report}", file=out)


def print_report(args, result, report_to, **kw) -> None:
    """The report (its warnings in it), or with --quiet the warnings alone on stderr."""
    from axbycz.findings import in_words
    from axbycz.report.text_report import format_report
    if not args.quiet:
        print(format_report(result, audience="cli", details=getattr(args, "details", False), **kw), file=report_to)
        return
    for w in result.warnings:
        print(f"warning: {in_words(w, 'cli')}", file=sys.stderr)


def apply_inversions(ds, items) -> list:
    """--invert POSE: replace that pose by its inverse in the dataset (in memory)."""
    import numpy as np
    done: list = []
    for name in items or []:
        if name in done:
            raise UsageError(f"--invert {name} given twice (twice cancels out: give it once, or not at all)")
        if name not in ds.poses or (ds.kind == "joints" and name != "B"):
            raise UsageError(f"--invert: {name} is not a measured pose of this file "
                             f"({'B' if ds.kind == 'joints' else ', '.join(ds.poses)})")
        if name in ds.covariances:
            raise UsageError(f"--invert {name}: the file gives covariances of {name}; invert them in the file")
        ds.poses[name] = np.linalg.inv(ds.poses[name])
        done.append(name)
    return done


def parse_prefixes(items) -> dict:
    out = {}
    for item in items or []:
        name, eq, prefix = item.partition("=")
        if not eq or name not in "ABC" or not prefix:
            raise UsageError(f"--prefix: expected POSE=PREFIX with POSE in A/B/C, got {item!r}")
        out[name] = prefix
    return out
