#!/usr/bin/env python3
"""The code's shape limits (issue 33): no source file over --max-file-lines lines, no function over
--max-function-lines lines.

A function's length is counted from the line of its opening brace to the line of its closing brace, both
included, so a long signature does not count but everything in the body does (lambdas and local classes are
part of the function that holds them). Functions are found by brace matching on the text with comments,
string and character literals (raw strings included) and preprocessor lines blanked out: a brace block is a
function when the text before it, back to the previous ';', '{' or '}', ends in a parameter list, optionally
followed by qualifiers (const, noexcept, override, a trailing return type) or a constructor's initialiser
list. Namespaces, classes, structs, unions, enums and extern "C" blocks are scopes searched further;
anything else (aggregate initialisers, a lambda assigned at namespace scope) is skipped.

Usage: check_code_shape.py [--max-function-lines N] [--max-file-lines N] PATH...   (folders: their .h / .cc)
Prints one line per offender, `path:line: what`, and exits 1 when there is one.
"""
import argparse
import re
import sys
from pathlib import Path

SOURCE_SUFFIXES = {".h", ".cc", ".hpp", ".cpp"}


def blank_non_code(text):
    """The text with comments, literals and preprocessor lines replaced by spaces (newlines kept)."""
    out = []
    i, n = 0, len(text)
    at_line_start = True
    while i < n:
        c = text[i]
        if at_line_start and c == "#":
            # A preprocessor directive, with its continuation lines.
            while i < n and text[i] != "\n":
                if text[i] == "\\" and i + 1 < n and text[i + 1] == "\n":
                    out.append(" \n")
                    i += 2
                    continue
                out.append(" ")
                i += 1
            continue
        if c == "\n":
            out.append(c)
            i += 1
            at_line_start = True
            continue
        if c in " \t":
            out.append(c)
            i += 1
            continue
        at_line_start = False
        if text.startswith("//", i):
            while i < n and text[i] != "\n":
                out.append(" ")
                i += 1
        elif text.startswith("/*", i):
            end = text.find("*/", i + 2)
            end = n if end < 0 else end + 2
            out.append(re.sub(r"[^\n]", " ", text[i:end]))
            i = end
        elif c == "R" and text.startswith('R"', i) and (i == 0 or not (text[i - 1].isalnum() or text[i - 1] == "_")):
            m = re.match(r'R"([^(\s]{0,16})\(', text[i:])
            if not m:
                out.append(c)
                i += 1
                continue
            end = text.find(")" + m.group(1) + '"', i)
            end = n if end < 0 else end + len(m.group(1)) + 2
            out.append('""' + re.sub(r"[^\n]", " ", text[i + 2:end]))
            i = end
        elif c in "\"'":
            # A digit separator (1'000'000) is not a character literal.
            if c == "'" and i > 0 and text[i - 1].isalnum() and i + 1 < n and text[i + 1].isalnum():
                out.append(" ")
                i += 1
                continue
            j = i + 1
            while j < n and text[j] != c and text[j] != "\n":
                j += 2 if text[j] == "\\" else 1
            out.append(c + " " * (min(j, n) - i - 1) + (c if j < n else ""))
            i = j + 1
        else:
            out.append(c)
            i += 1
    return "".join(out)


SCOPE_RE = re.compile(r"\b(namespace|class|struct|union|enum)\b|\bextern\s*\"")
QUALIFIERS_RE = re.compile(r"\)\s*((const|noexcept|override|final|mutable|volatile|&|&&|throw\s*\(\s*\))\s*)*"
                           r"(->[^;{}()]*)?$")


def matching_brace(code, open_at):
    depth = 0
    for k in range(open_at, len(code)):
        if code[k] == "{":
            depth += 1
        elif code[k] == "}":
            depth -= 1
            if depth == 0:
                return k
    return len(code) - 1


def is_function_head(head):
    head = head.strip()
    if not head or head.endswith("=") or "=" in re.sub(r"(operator\s*\S+|==|!=|<=|>=|\[=\]|\[&\]|=\s*default)", "", head.split("(")[0]):
        return False
    if QUALIFIERS_RE.search(head):
        return True
    # A constructor's initialiser list: `...) : a_(x), b_{y}` (its braces are blanked by the caller).
    return re.search(r"\)\s*(noexcept\s*)?:\s*[\w:<>]+\s*[({]", head) is not None


def head_name(head):
    # A constructor's name is before its initialiser list.
    init = re.search(r"\)\s*(noexcept\s*)?:(?!:)", head)
    if init:
        head = head[:init.start() + 1]
    m = re.search(r"([~\w:]+|operator\s*[^\s(]+)\s*\([^()]*(\([^()]*\)[^()]*)*\)[^()]*$", head.strip())
    return m.group(1) if m else head.strip().split("\n")[-1][:60]


def functions(code, start=0, end=None):
    """(name, first line, length in lines) of every function in code[start:end], scopes searched."""
    end = len(code) if end is None else end
    found = []
    i = start
    head_start = start
    while i < end:
        c = code[i]
        if c in ";}":
            head_start = i + 1
        elif c == "{":
            close = matching_brace(code, i)
            head = code[head_start:i]
            # An initialiser list's braces (`b_{y}`) belong to the head: look through them.
            if re.search(r"\)\s*(noexcept\s*)?:\s*[\w:<>]+\s*$", head) or re.search(r",\s*[\w:<>]+\s*$", head) and \
                    re.search(r"\)\s*(noexcept\s*)?:", head):
                i = close + 1
                continue
            scope = SCOPE_RE.search(head)
            if scope and "(" not in head[:scope.start()] and not is_function_head(head):
                found += functions(code, i + 1, close)
            elif is_function_head(head):
                first = code.count("\n", 0, i) + 1
                last = code.count("\n", 0, close) + 1
                found.append((head_name(head), first, last - first + 1))
            head_start = close + 1
            i = close
        i += 1
    return found


def sources(paths):
    for p in map(Path, paths):
        if p.is_dir():
            yield from sorted(f for f in p.rglob("*") if f.suffix in SOURCE_SUFFIXES and f.is_file())
        else:
            yield p


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("paths", nargs="+")
    ap.add_argument("--max-function-lines", type=int, default=80)
    ap.add_argument("--max-file-lines", type=int, default=600)
    a = ap.parse_args()
    offenders = 0
    for path in sources(a.paths):
        text = path.read_text(encoding="utf-8", errors="replace")
        lines = text.count("\n") + (0 if text.endswith("\n") else 1)
        if lines > a.max_file_lines:
            print(f"{path}:1: file of {lines} lines (at most {a.max_file_lines})")
            offenders += 1
        for name, line, length in functions(blank_non_code(text)):
            if length > a.max_function_lines:
                print(f"{path}:{line}: {name}: {length} lines (at most {a.max_function_lines})")
                offenders += 1
    if offenders:
        print(f"{offenders} over the limits", file=sys.stderr)
    return 1 if offenders else 0


if __name__ == "__main__":
    sys.exit(main())
