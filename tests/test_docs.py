"""The user documentation stays true: README.md, docs/ and CHANGELOG.md.

- every relative link and image resolves (a file, and a heading for ``#anchor`` links);
- every `brdf-fit ...` command in a code block parses against the CLI's own parser
  (in-process, nothing runs); every Python block compiles;
- the README stays short, and docs/index.md lists every page;
- CHANGELOG.md's latest version is the package's, as `brdf-fit --version` reports it.
"""

from __future__ import annotations

import re
import shlex
import tomllib
from pathlib import Path

import pytest

from cli.app import UsageError, build_parser

ROOT = Path(__file__).resolve().parent.parent
DOCS = ROOT / "docs"
PAGES = sorted([ROOT / "README.md", ROOT / "CHANGELOG.md", *DOCS.glob("*.md")])
README_MAX_LINES = 200

FENCE = re.compile(r"^(`{3,})(\w*)[^\n]*\n(.*?)^\1\s*$", re.M | re.S)
LINK = re.compile(r"!?\[(?:[^\[\]]|\[[^\]]*\])*\]\(([^()\s]+)(?:\s+\"[^\"]*\")?\)")
INLINE_CODE = re.compile(r"`[^`\n]*`")
HEADING = re.compile(r"^#{1,6}\s+(.*?)\s*#*\s*$", re.M)
COMMAND = re.compile(r"^(?:\S*/)?brdf-fit$")
SHELL_STOPS = {"|", "||", "&&", ";", "&", ">", ">>", "<", "2>", "2>&1"}


def page_id(path: Path) -> str:
    return str(path.relative_to(ROOT))


def fenced_blocks(text: str) -> list[tuple[str, str]]:
    """(language, body) of every fenced code block."""
    return [(m.group(2).lower(), m.group(3)) for m in FENCE.finditer(text)]


def prose(text: str) -> str:
    """The text outside code blocks and inline code (where links are links)."""
    return INLINE_CODE.sub("", FENCE.sub("", text))


def slug(heading: str) -> str:
    """GitHub's anchor for a heading: lower case, punctuation dropped, spaces to hyphens."""
    text = re.sub(r"!?\[([^\]]*)\]\([^)]*\)", r"\1", heading)  # a link's text only
    text = re.sub(r"[^\w\- ]", "", text.replace("`", "").lower())
    return text.replace(" ", "-")


def anchors(path: Path) -> set[str]:
    seen: dict[str, int] = {}
    out = set()
    for heading in HEADING.findall(FENCE.sub("", path.read_text())):
        base = slug(heading)
        n = seen.get(base, 0)
        seen[base] = n + 1
        out.add(base if n == 0 else f"{base}-{n}")
    return out


def relative_links(path: Path) -> list[str]:
    targets = LINK.findall(prose(path.read_text()))
    return [t for t in targets if not re.match(r"^[a-z][a-z0-9+.-]*:", t)]


def shell_commands(body: str) -> list[str]:
    """The logical lines of a shell block (continuations joined), comments dropped."""
    lines, current = [], ""
    for line in body.splitlines():
        if line.rstrip().endswith("\\"):
            current += line.rstrip()[:-1] + " "
            continue
        lines.append(current + line)
        current = ""
    if current:
        lines.append(current)
    return [line for line in lines if line.strip()]


def brdf_fit_arguments(line: str) -> list[str] | None:
    """The arguments of the `brdf-fit` command on a shell line, or None if it has none."""
    if "brdf-fit" not in line:
        return None
    lexer = shlex.shlex(line, posix=True, punctuation_chars="|&;<>")
    lexer.whitespace_split = True
    lexer.commenters = "#"
    tokens = list(lexer)
    for i, token in enumerate(tokens):
        if COMMAND.match(token):
            args = []
            for arg in tokens[i + 1 :]:
                if arg in SHELL_STOPS:
                    break
                args.append(arg)
            return args
    return None


def documented_commands() -> list[tuple[str, list[str]]]:
    out = []
    for path in PAGES:
        for lang, body in fenced_blocks(path.read_text()):
            if lang not in ("", "sh", "bash", "shell", "console"):
                continue
            for line in shell_commands(body):
                args = brdf_fit_arguments(line)
                if args is not None:
                    out.append((f"{page_id(path)}: {' '.join(args)[:60]}", args))
    return out


COMMANDS = documented_commands()


def test_docs_pages_exist():
    assert (DOCS / "index.md").is_file()
    assert len(COMMANDS) >= 10, "the pages show the commands in code blocks"


@pytest.mark.parametrize("path", PAGES, ids=page_id)
def test_docs_links_resolve(path):
    broken = []
    for target in relative_links(path):
        file_part, _, anchor = target.partition("#")
        resolved = (path.parent / file_part).resolve() if file_part else path
        if not resolved.exists():
            broken.append(f"{target} (no such file)")
        elif anchor and resolved.suffix == ".md" and anchor not in anchors(resolved):
            broken.append(f"{target} (no heading #{anchor} in {page_id(resolved)})")
    assert not broken, f"{page_id(path)}: broken links: {broken}"


@pytest.mark.parametrize("name,args", COMMANDS, ids=[name for name, _ in COMMANDS])
def test_docs_command_parses(name, args):
    parser = build_parser()
    try:
        parsed = parser.parse_args(args)
    except UsageError as exc:
        pytest.fail(f"{name}: brdf-fit {shlex.join(args)}: {exc}")
    except SystemExit as exc:  # --help, --version
        assert exc.code == 0, name
        return
    assert parsed.command is not None, f"{name}: no subcommand"


@pytest.mark.parametrize("path", PAGES, ids=page_id)
def test_docs_python_blocks_compile(path):
    for lang, body in fenced_blocks(path.read_text()):
        if lang in ("python", "py"):
            compile(body, page_id(path), "exec")


def test_docs_readme_is_short():
    lines = (ROOT / "README.md").read_text().count("\n")
    assert lines <= README_MAX_LINES, f"README.md has {lines} lines (at most {README_MAX_LINES})"


def test_docs_index_lists_every_page():
    listed = {t.partition("#")[0] for t in relative_links(DOCS / "index.md")}
    missing = [p.name for p in DOCS.glob("*.md") if p.name != "index.md" and p.name not in listed]
    assert not missing, f"docs/index.md does not link {missing}"


def test_docs_changelog_version_is_the_package_version(capsys):
    pyproject = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]["version"]
    versions = re.findall(r"^## \[?(\d+\.\d+\.\d+)\]?", (ROOT / "CHANGELOG.md").read_text(), re.M)
    assert versions, "CHANGELOG.md has no '## X.Y.Z' entry"
    assert versions[0] == pyproject, f"CHANGELOG's latest {versions[0]}, pyproject {pyproject}"
    with pytest.raises(SystemExit):
        build_parser().parse_args(["--version"])
    reported = capsys.readouterr().out.split()[-1]
    assert reported == pyproject, (
        f"brdf-fit --version reports {reported}, pyproject.toml says {pyproject}: reinstall "
        "(bash scripts/bootstrap.sh setup)"
    )
