"""Sampled mutation check: small AST mutations of the maths, each run against the file's own tests.

A mutant is one change at one site: an arithmetic operator (+ -, * /, ** *), a comparison
(< <=, > >=, == !=, is / is not, in / not in), and/or, a dropped unary minus or ``not``, a numeric
constant (c -> 2c, 0 -> 1), True/False, a returned value (-> None), min/max swapped, abs() dropped.
Strings, f-strings, annotations and docstrings are left alone. Every mutant is written into a
private copy of the repository under a temporary directory (a snapshot taken as the run begins: the
worktree is never touched, and editing it during a run changes nothing in the run) and
killed when the file's narrow tests fail (or run past a timeout); a survivor is run again on the
wider selection, and what still survives is listed. A fixed seed draws the same sample every run.

    python tools/mutate.py --per-file 40 --seed 21 --jobs 2 [--files companion/nav/longitude.py ...]
    python tools/mutate.py --show companion/nav/longitude.py 17   # print one mutant as a diff

Not part of CI (tools/mutation.sh runs it with the README's numbers).
"""

from __future__ import annotations

import argparse
import ast
import concurrent.futures as cf
import difflib
import json
import os
import random
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent

NAV_WIDE = ["tests/test_nav_alignment.py", "tests/test_nav_covariance.py", "tests/test_nav_fusion.py",
            "tests/test_nav_longitude.py", "tests/test_nav_multiposition.py", "tests/test_nav_paper.py",
            "tests/test_nav_ray.py", "tests/test_strapdown.py"]
# file -> its narrow tests (the tests that exist to check it)
NARROW = {
    "companion/nav/_check.py": ["tests/test_nav_alignment.py", "tests/test_nav_longitude.py"],
    "companion/nav/alignment.py": ["tests/test_nav_alignment.py"],
    "companion/nav/constants.py": ["tests/test_nav_alignment.py", "tests/test_nav_longitude.py"],
    "companion/nav/fusion.py": ["tests/test_nav_fusion.py"],
    "companion/nav/longitude.py": ["tests/test_nav_longitude.py", "tests/test_nav_paper.py"],
    "companion/nav/multiposition.py": ["tests/test_nav_multiposition.py",
                                       "tests/test_replay.py::test_two_positions_need_a_turn_of_sixty_degrees"],
    "companion/nav/ray.py": ["tests/test_nav_ray.py"],
    "companion/nav/rotation.py": ["tests/test_nav_alignment.py", "tests/test_strapdown.py"],
    "companion/nav/solution.py": ["tests/test_nav_covariance.py"],
    "companion/nav/strapdown.py": ["tests/test_strapdown.py"],
    "companion/solve/estimate.py": ["tests/test_estimate.py"],
    "companion/solve/segment.py": ["tests/test_segment.py"],
    "companion/stream/gapfill.py": ["tests/test_gapfill.py"],
}
# the wider, still in-process selection a survivor is run on
# (test_stops, 50 s of CPU, and the live and end-to-end tests are left out: see the README)
WIDE = [*NAV_WIDE, "tests/test_estimate.py", "tests/test_sigma_floor.py", "tests/test_segment.py",
        "tests/test_gapfill.py", "tests/test_turn.py", "tests/test_carry.py"]

_BINOP_SWAP = {ast.Add: ast.Sub, ast.Sub: ast.Add, ast.Mult: ast.Div, ast.Div: ast.Mult,
               ast.Pow: ast.Mult, ast.FloorDiv: ast.Div, ast.Mod: ast.FloorDiv}
_CMP_SWAP = {ast.Lt: ast.LtE, ast.LtE: ast.Lt, ast.Gt: ast.GtE, ast.GtE: ast.Gt, ast.Eq: ast.NotEq,
             ast.NotEq: ast.Eq, ast.Is: ast.IsNot, ast.IsNot: ast.Is, ast.In: ast.NotIn,
             ast.NotIn: ast.In}


class _Sites(ast.NodeTransformer):
    """Walks the tree numbering every mutation site; with ``target`` set, applies that one."""

    def __init__(self, target: int | None = None):
        self.count = 0
        self.target = target
        self.sites: list[tuple[int, str]] = []  # (line, what)

    def _site(self, node: ast.AST, what: str) -> bool:
        k = self.count
        self.count += 1
        self.sites.append((getattr(node, "lineno", 0), what))
        return k == self.target

    # never inside strings, annotations or docstrings
    def visit_JoinedStr(self, node):
        return node

    def visit_AnnAssign(self, node):
        if node.value is not None:
            node.value = self.visit(node.value)
        return node

    def visit_FunctionDef(self, node):
        node.body = [self.visit(s) for s in node.body]
        node.decorator_list = [self.visit(d) for d in node.decorator_list]
        node.args.defaults = [self.visit(d) for d in node.args.defaults]
        node.args.kw_defaults = [d if d is None else self.visit(d) for d in node.args.kw_defaults]
        return node

    visit_AsyncFunctionDef = visit_FunctionDef

    def visit_BinOp(self, node):
        self.generic_visit(node)
        new = _BINOP_SWAP.get(type(node.op))
        if new is not None and self._site(node, f"{type(node.op).__name__} -> {new.__name__}"):
            node.op = new()
        return node

    def visit_AugAssign(self, node):
        self.generic_visit(node)
        new = _BINOP_SWAP.get(type(node.op))
        if new is not None and self._site(node, f"{type(node.op).__name__}= -> {new.__name__}="):
            node.op = new()
        return node

    def visit_Compare(self, node):
        self.generic_visit(node)
        for i, op in enumerate(node.ops):
            new = _CMP_SWAP.get(type(op))
            if new is not None and self._site(node, f"{type(op).__name__} -> {new.__name__}"):
                node.ops[i] = new()
        return node

    def visit_BoolOp(self, node):
        self.generic_visit(node)
        new = ast.Or if isinstance(node.op, ast.And) else ast.And
        if self._site(node, f"{type(node.op).__name__} -> {new.__name__}"):
            node.op = new()
        return node

    def visit_UnaryOp(self, node):
        self.generic_visit(node)
        if isinstance(node.op, (ast.Not, ast.USub)) and self._site(node, f"drop {type(node.op).__name__}"):
            return node.operand
        return node

    def visit_Constant(self, node):
        v = node.value
        if isinstance(v, bool):
            if self._site(node, f"{v} -> {not v}"):
                return ast.copy_location(ast.Constant(not v), node)
        elif isinstance(v, (int, float)) and not isinstance(v, complex):
            new = 1 if v == 0 else v * 2
            if self._site(node, f"{v!r} -> {new!r}"):
                return ast.copy_location(ast.Constant(new), node)
        return node

    def visit_Return(self, node):
        self.generic_visit(node)
        v = node.value
        returns_none = v is None or (isinstance(v, ast.Constant) and v.value is None)
        if not returns_none and self._site(node, "return -> return None"):
            node.value = None
        return node

    def visit_Call(self, node):
        self.generic_visit(node)
        f = node.func
        name = f.id if isinstance(f, ast.Name) else f.attr if isinstance(f, ast.Attribute) else None
        if name in ("min", "max", "minimum", "maximum"):
            swap = {"min": "max", "max": "min", "minimum": "maximum", "maximum": "minimum"}[name]
            if self._site(node, f"{name} -> {swap}"):
                if isinstance(f, ast.Name):
                    f.id = swap
                else:
                    f.attr = swap
        elif name in ("abs", "fabs") and len(node.args) == 1 and self._site(node, f"drop {name}()"):
            return node.args[0]
        return node


def _strip_docstrings(tree: ast.AST) -> None:
    for node in ast.walk(tree):
        if isinstance(node, (ast.Module, ast.FunctionDef, ast.AsyncFunctionDef, ast.ClassDef)):
            body = node.body
            if body and isinstance(body[0], ast.Expr) and isinstance(body[0].value, ast.Constant) \
                    and isinstance(body[0].value.value, str):
                if len(body) > 1:
                    del body[0]  # (a pass in its place would precede `from __future__`)
                else:
                    body[0] = ast.Pass()


def _parse(path: Path) -> ast.Module:
    tree = ast.parse(path.read_text())
    _strip_docstrings(tree)
    return tree


def sites(path: Path) -> list[tuple[int, str]]:
    s = _Sites()
    s.visit(_parse(path))
    return s.sites


def mutant_source(path: Path, k: int) -> str:
    tree = _parse(path)
    s = _Sites(target=k)
    tree = s.visit(tree)
    ast.fix_missing_locations(tree)
    out = ast.unparse(tree)
    compile(out, str(path), "exec")  # a mutant that does not compile would count as killed
    return out


def _pytest(tree: Path, tests: list[str], timeout_s: float) -> str:
    """'killed', 'survived' or 'timeout' for the tests run in the copy ``tree``."""
    env = dict(os.environ, PYTHONDONTWRITEBYTECODE="1", PYTHONPATH=str(tree))
    env.pop("HYPOTHESIS_PROFILE", None)  # the fixed (derandomised) profile of tests/conftest.py
    cmd = [sys.executable, "-m", "pytest", "-x", "-q", "-p", "no:cacheprovider", "--no-header",
           "-o", "addopts=", *tests]
    try:
        r = subprocess.run(cmd, cwd=tree, env=env, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
                           timeout=timeout_s)
    except subprocess.TimeoutExpired:
        return "timeout"
    return "survived" if r.returncode == 0 else "killed"


def _copy_tree(dst: Path, root: Path = ROOT) -> None:
    for name in ("companion", "tests", "sitl_replay", "configs", "docs", "pyproject.toml", "README.md"):
        src = root / name
        if src.is_dir():
            shutil.copytree(src, dst / name, ignore=shutil.ignore_patterns("__pycache__", "*.pyc"))
        elif src.exists():
            shutil.copy2(src, dst / name)


def _worker(job: tuple[str, int, str, float, str]) -> dict:
    rel, k, what, timeout_s, base = job
    snapshot = Path(base) / "snapshot"  # the worktree as it was when the run began
    tree = Path(base) / f"w{os.getpid()}"
    if not tree.exists():
        _copy_tree(tree, snapshot)
    target = tree / rel
    original = (snapshot / rel).read_text()
    try:
        target.write_text(mutant_source(snapshot / rel, k))
        verdict = _pytest(tree, NARROW[rel], timeout_s)
        stage = "narrow"
        if verdict == "survived":
            wide = [t for t in WIDE if t not in NARROW[rel]]
            verdict = _pytest(tree, wide, 4 * timeout_s)
            stage = "wide"
    finally:
        target.write_text(original)  # the copy goes back to the original for the next mutant
    return {"file": rel, "site": k, "what": what, "verdict": verdict, "stage": stage}


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--files", nargs="*", default=sorted(NARROW))
    ap.add_argument("--per-file", type=int, default=40)
    ap.add_argument("--seed", type=int, default=21)
    ap.add_argument("--jobs", type=int, default=2)
    ap.add_argument("--timeout-s", type=float, default=120.0, help="narrow tests' limit per mutant")
    ap.add_argument("--json", type=Path, help="write every verdict here")
    ap.add_argument("--show", nargs=2, metavar=("FILE", "SITE"), help="print one mutant as a diff")
    args = ap.parse_args(argv)

    if args.show:
        rel, k = args.show[0], int(args.show[1])
        before = ast.unparse(_parse(ROOT / rel)).splitlines()
        after = mutant_source(ROOT / rel, k).splitlines()
        print("\n".join(difflib.unified_diff(before, after, rel, f"{rel} (mutant {k})", lineterm="")))
        return 0

    for rel in args.files:
        if rel not in NARROW:
            ap.error(f"{rel}: no narrow tests are mapped to it (NARROW in {Path(__file__).name})")
    t0 = time.monotonic()
    results = []
    with tempfile.TemporaryDirectory(prefix="mutation-") as base:
        # sites, mutants and tests all come from this copy of the worktree as the run began:
        # editing the worktree during a run changes nothing in it
        snapshot = Path(base) / "snapshot"
        _copy_tree(snapshot)
        rng = random.Random(args.seed)
        jobs = []
        for rel in args.files:
            all_sites = sites(snapshot / rel)
            chosen = sorted(rng.sample(range(len(all_sites)), min(args.per_file, len(all_sites))))
            jobs += [(rel, k, f"L{all_sites[k][0]} {all_sites[k][1]}", args.timeout_s) for k in chosen]
        with cf.ProcessPoolExecutor(max_workers=args.jobs) as pool:
            futures = [pool.submit(_worker, (*j, base)) for j in jobs]
            for n_done, fut in enumerate(cf.as_completed(futures), 1):
                res = fut.result()
                results.append(res)
                mark = "SURVIVED" if res["verdict"] == "survived" else res["verdict"]
                print(f"[{n_done}/{len(jobs)}] {mark:8s} {res['file']} #{res['site']} {res['what']}",
                      flush=True)
    results.sort(key=lambda r: (r["file"], r["site"]))
    print(f"\n{len(results)} mutants in {time.monotonic() - t0:.0f} s (seed {args.seed}, "
          f"{args.per_file} a file, {args.jobs} jobs)\n")
    print("| file | mutants | killed | kill rate |")
    print("| --- | ---: | ---: | ---: |")
    for rel in args.files:
        mine = [r for r in results if r["file"] == rel]
        killed = sum(r["verdict"] != "survived" for r in mine)
        rate = 100.0 * killed / len(mine) if mine else float("nan")
        print(f"| {rel} | {len(mine)} | {killed} | {rate:.0f} % |")
    survivors = [r for r in results if r["verdict"] == "survived"]
    if survivors:
        print("\nSurvivors (narrow and wide tests pass):")
        for r in survivors:
            print(f"- {r['file']} #{r['site']}: {r['what']}")
    if args.json:
        args.json.write_text(json.dumps(results, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
