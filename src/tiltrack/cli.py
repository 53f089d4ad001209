"""The `tiltrack` command.

    tiltrack paper --out DIR            the paper's experiment (Table I, Fig. 5)
    tiltrack run FILE.toml --out DIR    any scenario file (or a built-in name)
    tiltrack scenarios                  the built-in scenarios
    tiltrack show NAME                  a built-in scenario's resolved TOML

Bad input prints one line naming the field and the allowed range, and exits with status 2.
"""

import argparse
import math
import sys
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from tiltrack.params import ParameterError, Scenario

EXIT_BAD_INPUT = 2


def _resolve(spec: str) -> Scenario:
    from tiltrack.scenario import builtin_names, load_builtin, load_scenario

    if spec in builtin_names() and not Path(spec).exists():
        return load_builtin(spec)
    return load_scenario(spec)


def _json_safe(value: Any) -> Any:
    if isinstance(value, dict):
        return {k: _json_safe(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [_json_safe(v) for v in value]
    if isinstance(value, float) and not math.isfinite(value):
        return None
    return value


def _run_and_write(scenario: Scenario, out: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    from tiltrack.experiments import fig5 as experiment
    from tiltrack.io import json_writer, summary_dict, text_writer, trace_csv, write_atomically
    from tiltrack.plotting import PANELS, single_panel

    data = experiment.run(scenario)
    figure = experiment.plot(data)

    def png(fig: Any) -> Any:
        return lambda path: fig.savefig(path, format="png", dpi=110)

    writers = {
        "trace.csv": text_writer(trace_csv(data.result)),
        "summary.json": json_writer(_json_safe(summary_dict(data.result, data.metrics))),
        "fig5.png": png(figure),
    }
    for name in PANELS:
        writers[f"fig5_{name}.png"] = png(single_panel(name, data.result))
    written = write_atomically(out, writers)
    m = data.metrics
    print(f"{scenario.name}: {scenario.simulation.n_steps} steps at "
          f"{scenario.simulation.control_rate:g} Hz")
    for name, d in m["decay"].items():
        fitted = "n/a" if d["fitted_rate"] is None else f"{d['fitted_rate']:.4f}"
        print(f"  {name}: decay rate {fitted} 1/s (eq. 9: {d['eq9_rate']:.4f}), "
              f"final {m['final_errors_px'][name]:+.2e} px")
    ss = m["steady_state"]
    meas = ss["measured"]
    line = f"  steady state (last {ss['window_s']:g} s): v {meas['v']:.4f} m/s, w {meas['w']:.4f} rad/s"
    if ss["analytic"] is not None:
        line += f" (analytic: v {ss['analytic']['v']:.4f}, w {ss['analytic']['w']:.4f})"
    print(line)
    print(f"  min SI {m['min_si_px']:.1f} px")
    print(f"wrote {len(written)} files to {out}")


def _parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="tiltrack", description=__doc__.split("\n")[0])
    sub = parser.add_subparsers(dest="command", required=True)
    paper = sub.add_parser("paper", help="run the paper's experiment (Table I, Fig. 5)")
    paper.add_argument("--out", required=True, type=Path, help="output folder")
    run = sub.add_parser("run", help="run a scenario file")
    run.add_argument("scenario", help="a scenario TOML file, or a built-in name")
    run.add_argument("--out", required=True, type=Path, help="output folder")
    sub.add_parser("scenarios", help="list the built-in scenarios")
    show = sub.add_parser("show", help="print a scenario's resolved TOML")
    show.add_argument("name", help="a built-in name or a scenario file")
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of the `tiltrack` command; returns the exit status."""
    args = _parser().parse_args(argv)
    try:
        if args.command == "paper":
            from tiltrack.scenario import load_builtin

            _run_and_write(load_builtin("paper"), args.out)
        elif args.command == "run":
            _run_and_write(_resolve(args.scenario), args.out)
        elif args.command == "scenarios":
            from tiltrack.scenario import builtin_names, load_builtin

            for name in builtin_names():
                print(f"{name:10s} {load_builtin(name).description}")
        elif args.command == "show":
            from tiltrack.scenario import scenario_to_toml

            print(scenario_to_toml(_resolve(args.name)), end="")
    except ParameterError as exc:
        print(f"tiltrack: error: {exc}", file=sys.stderr)
        return EXIT_BAD_INPUT
    return 0


if __name__ == "__main__":
    sys.exit(main())
