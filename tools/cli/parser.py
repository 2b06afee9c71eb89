"""The command line's argument parser: a usage mistake is one line on stderr, never a page of usage.

argparse prints the whole usage block before ``invalid choice``; a user who typed ``--controller
sokka`` wants ``unknown controller 'sokka' (choose from soca, dsmc, ...)`` and, for a near miss, the
name they meant. ``--help`` still prints the full usage.
"""

from __future__ import annotations

import argparse
import difflib
import re
import sys
from typing import NoReturn

EXIT_USAGE = 2  # argparse's own code for a usage error (= BadInput)

_CHOICE = re.compile(
    r"^argument (?P<arg>[^:]+): invalid choice: (?P<value>'.*?'|\".*?\") \(choose from (?P<choices>.*)\)$"
)
_ARGUMENT = re.compile(r"^argument (?P<arg>[^:]+): (?P<rest>.*)$")


def _what(argument: str) -> str:
    """'--controller' -> 'controller'; 'COMMAND' -> 'command'; '-x/--xyz' -> 'xyz'; a positional
    argument's internal name ('what', 'action') says nothing to a user: 'choice'."""
    name = argument.split("/")[-1]
    if not name.startswith("-") and not name.isupper():
        return "choice"
    return name.lstrip("-").replace("-", " ").lower()


def one_line(message: str) -> str:
    """argparse's error message rewritten for one line: choices named plainly, a near miss suggested."""
    message = " ".join(message.split())
    m = _CHOICE.match(message)
    if m:
        value = m["value"][1:-1]
        choices = [c.strip()[1:-1] for c in m["choices"].split(", ")]
        close = difflib.get_close_matches(value, choices, n=1)
        hint = f"; did you mean {close[0]}?" if close else ""
        return f"unknown {_what(m['arg'])} {value!r} (choose from {', '.join(choices)}){hint}"
    m = _ARGUMENT.match(message)
    if m and m["rest"].startswith("unknown "):
        return m["rest"]  # a type= check that already names the option and the value
    return message


class OneLineParser(argparse.ArgumentParser):
    """An ArgumentParser whose usage errors are one line: ``formation run: unknown controller ...``.

    Sub-parsers made with ``add_subparsers().add_parser`` are of the same class, so every command
    gets it.
    """

    def error(self, message: str) -> NoReturn:
        line = one_line(message)
        hint = "" if line.startswith("unknown ") else f" ({self.prog} --help lists every option)"
        sys.stderr.write(f"{self.prog}: {line}{hint}\n")
        sys.exit(EXIT_USAGE)


def law_argument(text: str) -> str:
    """``--controller``'s type: a built-in or installed law's name, or a ``module:Class`` path."""
    from formation.controllers import LawError, law_names, resolve_law

    try:
        resolve_law(text)
    except LawError as exc:
        if ":" in text:
            raise argparse.ArgumentTypeError(f"unknown controller {text!r}: {exc.reason}") from None
        names = law_names()
        close = difflib.get_close_matches(text, names, n=1)
        hint = f"; did you mean {close[0]}?" if close else ""
        raise argparse.ArgumentTypeError(
            f"unknown controller {text!r} (choose from {', '.join(names)}, or a module:Class path){hint}"
        ) from None
    return text
