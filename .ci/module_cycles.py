#!/usr/bin/env python3
"""Module cycles in the workspace's crates: sibling modules that import each other.

For every crate under the workspace (a folder with Cargo.toml and src/), each .rs file is a
module (foo.rs and foo/mod.rs are `foo`; files of modules declared under `#[cfg(test)]` are
left out). Every `crate::a::b` and `super::x` path in a
module's non-test code, use-groups (`super::{a, b::c}`) spread out, (everything before its first `#[cfg(test)]`) is an edge to the
longest module it names. An edge between two modules counts between their ancestors that
are siblings (children of the deepest common module), so `render::relief -> render::shape`
and `render::shape::x -> render::relief` make `relief` and `shape` a cycle; a child using
its parent or a parent its child is not an edge. Prints each strongly connected group of
siblings and exits 1 when there is one.
    python3 .ci/module_cycles.py [CRATE_DIR ...]
    python3 .ci/module_cycles.py --self-test
"""
import pathlib, re, sys

ROOT = pathlib.Path(__file__).resolve().parent.parent
PATH = re.compile(r"\b(crate|super|self)((?:::[A-Za-z_][A-Za-z0-9_]*)+)")
# A path's head and any segments: `super` alone counts only before a group (`super::{..}`).
HEAD = re.compile(r"\b(crate|super|self)((?:::[A-Za-z_][A-Za-z0-9_]*)*)")


TEST_MOD = re.compile(r"#\[cfg\(test\)\]\s*(?:pub(?:\([^)]*\))?\s+)?mod\s+([A-Za-z_][A-Za-z0-9_]*)\s*;")


def modules(src):
    """Every module file of a crate, less those declared under `#[cfg(test)]`."""
    mods = {}
    for f in src.rglob("*.rs"):
        rel = f.relative_to(src).with_suffix("")
        parts = list(rel.parts)
        if parts[-1] == "mod" or (len(parts) == 1 and parts[0] in ("lib", "main")):
            parts = parts[:-1]
        if len(parts) >= 1 and parts[0] == "bin":
            continue
        mods[tuple(parts)] = f
    tests = set()
    for mod, f in mods.items():
        for name in TEST_MOD.findall(f.read_text()):
            tests.add(mod + (name,))
    return {
        m: f
        for m, f in mods.items()
        if not any(m[: len(t)] == t for t in tests)
    }


def expand(text):
    """Every path in `text`, with use-groups spread out: `super::{a, b::{c, self}}` gives
    `super::a`, `super::b::c` and `super::b`."""
    out = []
    for m in HEAD.finditer(text):
        path = m.group(0)
        rest = text[m.end() :]
        if not rest.startswith("::{"):
            if PATH.fullmatch(path):
                out.append(path)
            continue
        depth, i = 0, 2
        for i in range(2, len(rest)):
            depth += {"{": 1, "}": -1}.get(rest[i], 0)
            if depth == 0:
                break
        items, depth, start, inner = [], 0, 0, rest[3:i]
        for j, ch in enumerate(inner + ","):
            depth += {"{": 1, "}": -1}.get(ch, 0)
            if ch == "," and depth == 0:
                items.append(inner[start:j].strip())
                start = j + 1
        if PATH.fullmatch(path):
            out.append(path)
        for item in items:
            if item and item not in ("self", "*"):
                out.extend(expand(path + "::" + item))
    return out


def edges(mods):
    out = set()
    for mod, f in mods.items():
        text = f.read_text()
        text = text.split("#[cfg(test)]", 1)[0]
        text = re.sub(r"//[^\n]*", "", text)
        for path in expand(text):
            m = PATH.match(path)
            head, rest = m.group(1), m.group(2).split("::")[1:]
            if head == "crate":
                base = ()
            elif head == "super":
                base = mod[:-1]
                while rest and rest[0] == "super":
                    base, rest = base[:-1], rest[1:]
            else:
                base = mod
            # The longest module the path names (the rest is an item in it).
            target = base
            for p in rest:
                if target + (p,) not in mods:
                    break
                target = target + (p,)
            # Siblings under the deepest common module.
            k = 0
            while k < min(len(mod), len(target)) and mod[k] == target[k]:
                k += 1
            if k < len(mod) and k < len(target):
                out.add((mod[: k + 1], target[: k + 1]))
    return out


def cycles(nodes, es):
    graph = {n: set() for n in nodes}
    for a, b in es:
        graph.setdefault(a, set()).add(b)
        graph.setdefault(b, set())
    index, low, stack, on, found, counter = {}, {}, [], set(), [], [0]

    def strong(v):
        index[v] = low[v] = counter[0]
        counter[0] += 1
        stack.append(v)
        on.add(v)
        for w in graph[v]:
            if w not in index:
                strong(w)
                low[v] = min(low[v], low[w])
            elif w in on:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            group = []
            while True:
                w = stack.pop()
                on.discard(w)
                group.append(w)
                if w == v:
                    break
            if len(group) > 1:
                found.append(sorted(group))

    sys.setrecursionlimit(10000)
    for v in graph:
        if v not in index:
            strong(v)
    return found


def self_test():
    """The checker on a made-up crate: a cycle through a use-group, and one without."""
    import tempfile

    with tempfile.TemporaryDirectory() as d:
        src = pathlib.Path(d) / "src"
        (src / "a").mkdir(parents=True)
        (src / "lib.rs").write_text("mod a;")
        (src / "a" / "mod.rs").write_text("mod x; mod y; mod z;")
        (src / "a" / "x.rs").write_text("use super::{z, y::{self, Thing}};")
        (src / "a" / "y.rs").write_text("fn f() { crate::a::x::g(); }")
        (src / "a" / "z.rs").write_text("#[cfg(test)]\nmod t { use super::super::x; }")
        mods = modules(src)
        found = cycles(mods.keys(), edges(mods))
        assert found == [[("a", "x"), ("a", "y")]], found
        (src / "a" / "y.rs").write_text("use super::z::*;")
        assert cycles(mods.keys(), edges(mods)) == []
    print("self-test passed")


def main():
    if sys.argv[1:] == ["--self-test"]:
        self_test()
        return 0
    crates = [pathlib.Path(a) for a in sys.argv[1:]] or sorted(
        p.parent for p in ROOT.glob("*/Cargo.toml") if (p.parent / "src").is_dir()
    )
    bad = 0
    for c in crates:
        mods = modules(c / "src")
        es = edges(mods)
        for group in cycles(mods.keys(), es):
            bad += 1
            names = ", ".join("::".join(g) for g in group)
            print(f"{c.name}: {names}")
    if bad == 0:
        print(f"no module cycle in {len(crates)} crates")
    return 1 if bad else 0


if __name__ == "__main__":
    sys.exit(main())
