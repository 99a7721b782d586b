#!/usr/bin/env python3
"""Code-shape statistics of the workspace's non-test Rust code (issue 25).

    scripts/code-stats.py [--list]

Counts, per crate and in total, over every `.rs` file under crates/*/src and xtask/src
(skipping tests/, benches/, every `#[cfg(test)]` item, e.g. `mod tests { ... }`, and the
`tests.rs` files such an item names, `#[cfg(test)] mod tests;`):

- fn>60, fn>100: functions whose body spans more than 60 / 100 lines (from the `fn` line to
  the closing brace, both included; a nested fn or closure counts inside its parent too);
- args>=7: functions taking 7 or more parameters (`self` included, as clippy counts);
- err variants: variants of enums deriving `thiserror::Error`; `String` ones are those with a
  field of type `String` (also `Option<String>`, `Vec<String>`, tuples of them), split into
  free text (a tuple field, or a field named msg / message / reason / detail / why / what /
  error / cause / text) and others (a name, key, id, path given as text);
- map_err: `map_err(...)` calls whose argument contains `to_string()`; map_fmt: those
  whose argument builds text with `format!(` instead (an error flattened into text).

`--list` prints every counted function and site with its file and line.
"""

import re
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
FREE_TEXT = {"msg", "message", "reason", "detail", "details", "why", "what", "error", "cause",
             "text", "err"}


def strip(src):
    """Blank comments and the contents of string/char literals, keeping newlines."""
    out = []
    i, n = 0, len(src)
    while i < n:
        c = src[i]
        if src.startswith("//", i):
            j = src.find("\n", i)
            j = n if j < 0 else j
            out.append(" " * (j - i))
            i = j
        elif src.startswith("/*", i):
            depth, j = 1, i + 2
            while j < n and depth:
                if src.startswith("/*", j):
                    depth += 1
                    j += 2
                elif src.startswith("*/", j):
                    depth -= 1
                    j += 2
                else:
                    j += 1
            out.append(re.sub(r"[^\n]", " ", src[i:j]))
            i = j
        elif c == "r" and re.match(r'r#*"', src[i:i + 10]) and (i == 0 or not (src[i - 1].isalnum() or src[i - 1] == "_")):
            m = re.match(r'r(#*)"', src[i:])
            end = '"' + m.group(1)
            j = src.find(end, i + len(m.group(0)))
            j = n if j < 0 else j + len(end)
            out.append('""' + re.sub(r"[^\n]", " ", src[i + 2:j]))
            i = j
        elif c == '"':
            j = i + 1
            while j < n and src[j] != '"':
                j += 2 if src[j] == "\\" else 1
            out.append('"' + re.sub(r"[^\n]", " ", src[i + 1:j]) + '"')
            i = j + 1
        elif c == "'":
            # char literal ('a', '\n', '\u{..}') vs lifetime ('a)
            m = re.match(r"'(\\.[^']*|[^\\'])'", src[i:i + 12])
            if m:
                out.append("' '".ljust(len(m.group(0))))
                i += len(m.group(0))
            else:
                out.append(c)
                i += 1
        else:
            out.append(c)
            i += 1
    return "".join(out)


def match_close(s, i, open_c, close_c):
    """Index of the bracket closing the one at s[i]."""
    depth = 0
    for j in range(i, len(s)):
        if s[j] == open_c:
            depth += 1
        elif s[j] == close_c:
            depth -= 1
            if depth == 0:
                return j
    return len(s) - 1


def remove_cfg_test(s):
    """Blank every item annotated `#[cfg(test)]` (a module, fn or impl)."""
    while True:
        m = re.search(r"#\[cfg\(test\)\]", s)
        if not m:
            return s
        # the item ends at its matching brace, or at `;` if one comes first (`mod tests;`)
        j = m.end()
        brace = s.find("{", j)
        semi = s.find(";", j)
        if semi >= 0 and (brace < 0 or semi < brace):
            end = semi
        else:
            end = match_close(s, brace, "{", "}")
        s = s[:m.start()] + re.sub(r"[^\n]", " ", s[m.start():end + 1]) + s[end + 1:]


def split_top(s, sep=","):
    """Split at top-level separators (outside (), [], {}, <>)."""
    parts, depth, cur = [], 0, []
    for k, c in enumerate(s):
        if c in "([{<":
            depth += 1
        elif c in ")]}" or (c == ">" and not (k > 0 and s[k - 1] == "-")):
            depth -= 1
        if c == sep and depth == 0:
            parts.append("".join(cur))
            cur = []
        else:
            cur.append(c)
    parts.append("".join(cur))
    return [p.strip() for p in parts if p.strip()]


FN_RE = re.compile(r"\bfn\s+([A-Za-z_][A-Za-z0-9_]*)\s*(<)?")


def functions(s):
    """(name, line, n_lines, n_args) of every fn with a body."""
    res = []
    for m in FN_RE.finditer(s):
        j = m.end()
        if m.group(2):
            j = match_close(s, m.end() - 1, "<", ">") + 1
        p = s.find("(", j)
        if p < 0:
            continue
        q = match_close(s, p, "(", ")")
        args = split_top(s[p + 1:q])
        # body: the first `{` or `;` after the signature (where clauses have no braces/semis)
        k = q + 1
        while k < len(s) and s[k] not in "{;":
            k += 1
        if k >= len(s) or s[k] == ";":
            continue
        end = match_close(s, k, "{", "}")
        line = s.count("\n", 0, m.start()) + 1
        n_lines = s.count("\n", m.start(), end) + 1
        res.append((m.group(1), line, n_lines, len(args)))
    return res


def error_variants(s):
    """(enum, variant, line, kind) for enums deriving thiserror::Error; kind in
    {None, 'free', 'other'}."""
    res = []
    for m in re.finditer(r"#\[derive\(([^)]*)\)\]", s):
        if not re.search(r"\b(thiserror::)?Error\b", m.group(1)):
            continue
        e = re.search(r"\benum\s+(\w+)[^{]*\{", s[m.end():])
        if not e or re.search(r"\b(struct|fn)\b", s[m.end():m.end() + e.start()]):
            continue
        start = m.end() + e.end() - 1
        body = s[start + 1:match_close(s, start, "{", "}")]
        body = re.sub(r"#\[(?:[^\[\]]|\[[^\]]*\])*\]", lambda a: re.sub(r"[^\n]", " ", a.group(0)), body)
        for v in split_top(body):
            vm = re.match(r"(\w+)\s*(.*)", v, re.S)
            if not vm:
                continue
            name, rest = vm.group(1), vm.group(2).strip()
            line = s.count("\n", 0, start + 1 + body.find(v)) + 1
            kind = None
            if rest.startswith("("):
                fields = split_top(rest[1:-1])
                if any(re.search(r"\bString\b", f) for f in fields):
                    kind = "free"
            elif rest.startswith("{"):
                for f in split_top(rest[1:-1]):
                    fm = re.match(r"(?:pub\s+)?(\w+)\s*:\s*(.*)", f, re.S)
                    if fm and re.search(r"\bString\b", fm.group(2)):
                        if fm.group(1) in FREE_TEXT or re.match(r"\(", fm.group(2).strip()):
                            kind = "free"
                        elif kind is None:
                            kind = "other"
            res.append((e.group(1), name, line, kind))
    return res


def map_err_sites(s):
    res = []
    for m in re.finditer(r"\bmap_err\s*\(", s):
        q = match_close(s, m.end() - 1, "(", ")")
        arg = s[m.end():q]
        if "to_string()" in arg or "format!(" in arg:
            kind = "map_err" if "to_string()" in arg else "map_fmt"
            res.append((s.count("\n", 0, m.start()) + 1, kind))
    return res


def crate_of(path):
    rel = path.relative_to(ROOT).parts
    return rel[1] if rel[0] == "crates" else rel[0]


def main():
    listing = "--list" in sys.argv
    files = sorted(list(ROOT.glob("crates/*/src/**/*.rs")) + list(ROOT.glob("xtask/src/**/*.rs")))
    stats = {}
    items = []
    for f in files:
        rel = f.relative_to(ROOT)
        # a module's test file (`#[cfg(test)] mod tests;` → foo/tests.rs) is test code too
        if "tests" in rel.parts or "benches" in rel.parts or rel.name == "tests.rs":
            continue
        s = remove_cfg_test(strip(f.read_text()))
        c = stats.setdefault(crate_of(f), dict.fromkeys(
            ["fns", "fn>60", "fn>100", "args>=7", "variants", "String", "free", "other",
             "map_err", "map_fmt"], 0))
        for name, line, n, a in functions(s):
            c["fns"] += 1
            c["fn>60"] += n > 60
            c["fn>100"] += n > 100
            c["args>=7"] += a >= 7
            if n > 60 or a >= 7:
                items.append(f"{rel}:{line}: fn {name}: {n} lines, {a} args")
        for enum, var, line, kind in error_variants(s):
            c["variants"] += 1
            if kind:
                c["String"] += 1
                c[kind] += 1
                items.append(f"{rel}:{line}: {enum}::{var} carries a String ({kind})")
        for line, kind in map_err_sites(s):
            c[kind] += 1
            items.append(f"{rel}:{line}: {kind}")
    cols = ["fns", "fn>60", "fn>100", "args>=7", "variants", "String", "free", "other", "map_err",
            "map_fmt"]
    head = f"{'crate':<12}" + "".join(f"{k:>9}" for k in cols)
    print(head)
    total = dict.fromkeys(cols, 0)
    for crate in sorted(stats):
        print(f"{crate:<12}" + "".join(f"{stats[crate][k]:>9}" for k in cols))
        for k in cols:
            total[k] += stats[crate][k]
    print(f"{'total':<12}" + "".join(f"{total[k]:>9}" for k in cols))
    if listing:
        print()
        print("\n".join(items))


if __name__ == "__main__":
    main()
