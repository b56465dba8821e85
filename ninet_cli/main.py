"""The ``ninet`` entry point: builds the Typer app and maps the library's errors to one line + exit 2."""

from __future__ import annotations

import os
import sys

import typer
from rich.markup import escape

from ninet.errors import NinetError
from ninet_cli import ablate, adapt, average, bench, data, demo, finetune, infer, info, pointcloud, proxies, pseudo_normals, synth, train, variants
from ninet_cli import eval as eval_cli
from ninet_cli import export as export_cli
from ninet_cli._util import err_console

app = typer.Typer(
    name="ninet",
    help="NINet stereo depth: train, infer, evaluate and build point clouds, on CPU or GPU.",
    no_args_is_help=True,
    add_completion=False,
    pretty_exceptions_enable=False,
)
app.command("variants")(variants.variants_command)
app.command("info")(info.info_command)
app.add_typer(data.app, name="data")
app.command("synth")(synth.synth_command)
app.command("train")(train.train_command)
app.command("finetune")(finetune.finetune_command)
app.command("adapt")(adapt.adapt_command)
app.command("infer")(infer.infer_command)
app.command("export")(export_cli.export_command)
app.command("demo")(demo.demo_command)
app.command("eval")(eval_cli.eval_command)
app.command("bench")(bench.bench_command)
app.command("ablate")(ablate.ablate_command)
app.command("pointcloud")(pointcloud.pointcloud_command)
app.command("pseudo-normals")(pseudo_normals.pseudo_normals_command)
app.command("proxies")(proxies.proxies_command)
app.command("average")(average.average_command)


def main(argv: list[str] | None = None) -> int:
    """Run the CLI on ``argv``; return the exit code. Bad input → one line on stderr, exit 2.

    Exit codes: 0 done (or interrupted with a checkpoint), 1 a failed job (a distributed peer lost),
    2 bad input, 3 training diverged (consecutive non-finite steps; the last good checkpoint is kept).
    """
    try:
        result = app(args=argv, prog_name="ninet", standalone_mode=False)
        return result if isinstance(result, int) else 0
    except NinetError as exc:
        if os.environ.get("NINET_DEBUG") == "1":
            raise
        err_console.print(f"[bold red]error:[/] {escape(str(exc))}", markup=True, highlight=False)  # a message may hold [brackets]
        return exc.exit_code
    except typer.Exit as exc:
        return exc.exit_code
    except typer.Abort:
        err_console.print("aborted")
        return 130
    except Exception as exc:  # usage errors (typer's vendored click): one line naming the command
        if hasattr(exc, "format_message") and hasattr(exc, "exit_code"):
            ctx = getattr(exc, "ctx", None)
            where = f"{ctx.command_path}: " if ctx is not None else ""
            err_console.print(f"[bold red]error:[/] {escape(where + exc.format_message())}", markup=True, highlight=False)
            return exc.exit_code
        raise


def run() -> None:
    """Console-script entry point."""
    sys.exit(main())


if __name__ == "__main__":
    run()
