"""mkdocs hooks: the command-line reference generated from echovox's parsers, and benches/RESULTS.md
included in the benchmarks page (so neither can drift from what the code and the benches say)."""

from __future__ import annotations

import argparse
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def _usage(parser: argparse.ArgumentParser) -> str:
    formatter = parser.formatter_class(parser.prog, width=100)
    formatter.add_usage(parser.usage, parser._actions, parser._mutually_exclusive_groups, prefix="")
    return formatter.format_help().strip()


def _options(parser: argparse.ArgumentParser) -> list[str]:
    rows = []
    for a in parser._actions:
        if isinstance(a, argparse._SubParsersAction) or a.help == argparse.SUPPRESS:
            continue
        names = ", ".join(f"`{o}`" for o in a.option_strings) or f"`{a.metavar or a.dest}`"
        text = (a.help or "").replace("|", "\\|").replace("\n", " ")
        if a.choices and not isinstance(a, argparse._SubParsersAction):
            text += f" (one of {', '.join(f'`{c}`' for c in a.choices)})"
        rows.append(f"| {names} | {text} |")
    return rows


def _section(parser: argparse.ArgumentParser, level: int) -> list[str]:
    out = [f"{'#' * level} `{parser.prog}`", ""]
    if parser.description:
        out += [parser.description.strip(), ""]
    out += ["```text", _usage(parser), "```", ""]
    rows = _options(parser)
    if rows:
        out += ["| option | what it does |", "|---|---|", *rows, ""]
    if parser.epilog:
        out += ["```bash", parser.epilog.strip().replace("example:", "").strip(), "```", ""]
    for a in parser._actions:
        if isinstance(a, argparse._SubParsersAction):
            for child in dict.fromkeys(a.choices.values()):
                out += _section(child, level + 1)
    return out


def cli_reference() -> str:
    from echovox.cli import build_parser

    top = build_parser()
    lines = []
    for a in top._actions:
        if isinstance(a, argparse._SubParsersAction):
            for child in dict.fromkeys(a.choices.values()):
                lines += _section(child, 3)
    return "\n".join(lines)


def on_page_markdown(markdown: str, page, config, files) -> str:
    if "<!-- cli-reference -->" in markdown:
        markdown = markdown.replace("<!-- cli-reference -->", cli_reference())
    if "<!-- results -->" in markdown:
        results = (ROOT / "benches" / "RESULTS.md").read_text(encoding="utf-8")
        body = results.split("\n", 1)[1]  # its own title aside
        markdown = markdown.replace("<!-- results -->", body.replace("\n# ", "\n## "))
    return markdown
