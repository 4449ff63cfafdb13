"""Prompt files shipped in ``popddl/llm/prompts/*.md`` and a small template language.

A template names its inputs as ``{{name}}`` (letters, digits, underscores). Rendering
demands exactly the variables the template names: a missing one, or one passed but never
used (usually a typo), is an M061 error. Everything else in the file is sent as written; a
line starting with ``<!--`` and ending with ``-->`` is a note for prompt authors, dropped
before sending.
"""

from __future__ import annotations

import re
from functools import cache
from importlib import resources

from popddl.llm.errors import line_col, llm_error

_VAR = re.compile(r"\{\{\s*([A-Za-z_][A-Za-z0-9_]*)\s*\}\}")
_NOTE = re.compile(r"(?m)^[ \t]*<!--.*?-->[ \t]*\n?")


def prompt_names() -> list[str]:
    folder = resources.files("popddl.llm").joinpath("prompts")
    return sorted(p.name[:-3] for p in folder.iterdir() if p.name.endswith(".md"))


@cache
def load_prompt(name: str) -> str:
    """The raw template text of prompt ``name`` (the file ``prompts/<name>.md``)."""
    if not re.fullmatch(r"[a-z0-9_]+", name):
        raise llm_error("M060", f"bad prompt name {name!r}", expected="lower-case letters, digits, _")
    resource = resources.files("popddl.llm").joinpath("prompts").joinpath(f"{name}.md")
    try:
        return resource.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise llm_error(
            "M060", f"no prompt named {name!r}",
            expected="one of " + ", ".join(prompt_names()), found=name,
        ) from None


def variables(template: str) -> list[str]:
    """The variable names a template uses, in order of first use."""
    return list(dict.fromkeys(m[1] for m in _VAR.finditer(template)))


def render_template(template: str, values: dict[str, object], *, source: str = "<prompt>") -> str:
    raw = template
    template = _NOTE.sub("", template)
    used = variables(template)
    missing = [v for v in used if v not in values]
    if missing:
        # located in the file as written, notes included
        offset = next(m.start() for m in _VAR.finditer(raw) if m[1] == missing[0])
        line, column = line_col(raw, offset)
        raise llm_error(
            "M061", f"prompt variable {missing[0]!r} has no value", file=source,
            line=line, column=column, expected="values for " + ", ".join(used),
            found="values for " + (", ".join(sorted(values)) or "nothing"),
        )
    unused = sorted(set(values) - set(used))
    if unused:
        raise llm_error(
            "M061", f"value given for {unused[0]!r}, which the prompt does not use",
            file=source, expected="values for " + (", ".join(used) or "nothing"),
            found="values for " + ", ".join(sorted(values)),
        )
    return _VAR.sub(lambda m: str(values[m[1]]), template).strip() + "\n"


def render(name: str, **values: object) -> str:
    """Prompt ``name`` with its ``{{variables}}`` filled in."""
    return render_template(load_prompt(name), values, source=f"popddl/llm/prompts/{name}.md")
