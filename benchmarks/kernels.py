"""Kernel launches counted from a compiled program's optimized HLO: what the benchmarks print beside
every timing (a proxy: the card's own time decides, benchmarks/RESULTS.md)."""

from __future__ import annotations

import re
from collections import Counter

# HLO instructions that launch no kernel of their own (control flow is counted through its bodies).
NO_KERNEL = {
    "parameter",
    "constant",
    "get-tuple-element",
    "tuple",
    "bitcast",
    "while",
    "conditional",
    "call",
    "after-all",
    "opt-barrier",
    "partition-id",
    "replica-id",
    "add-dependency",
}
_COMPUTATION = re.compile(r"^(?:ENTRY )?%?([\w.\-]+) .*\{$")
_INSTRUCTION = re.compile(r"^\s*(?:ROOT )?%?[\w.\-]+ = .*? ([\w\-]+)\((.*)$")


def kernel_launches(hlo_text: str) -> int:
    """Kernels one call of a compiled program launches, counted from its optimized HLO
    (``compiled.as_text()``): every instruction but the bookkeeping ones, a fusion as one, the body
    of a loop times its known trip count (once where XLA does not know it), the larger branch of a
    conditional. An estimate: a library call may launch several kernels, a copy none."""
    return sum(kernels_by_kind(hlo_text).values())


def kernels_by_kind(hlo_text: str) -> Counter[str]:
    """``kernel_launches`` split by what launches them: ``fusion:kLoop`` (and XLA's other fusion
    kinds; a custom fusion by its backend, such as ``fusion:__triton_gemm``), ``custom-call:TARGET``
    (a library call such as cuBLAS), else the instruction's name (``copy``, ``sort``...)."""
    return _count_kernels(hlo_text, _kind)


def kernels_by_scope(hlo_text: str, scopes: set[str]) -> Counter[str]:
    """``kernel_launches`` split by the named scopes (``jax.named_scope``) of the ops they compute:
    each kernel under the path of those of ``scopes`` that its op's name passes through, joined by
    ``/`` (``update_learners/critic``), or ``(other)``. A fusion counts under its root op's name."""

    def scope(_op: str, rest: str) -> str:
        name = re.search(r'op_name="([^"]*)"', rest)
        parts = [p for p in (name.group(1).split("/") if name else []) if p in scopes]
        return "/".join(parts) or "(other)"

    return _count_kernels(hlo_text, scope)


def _count_kernels(hlo_text: str, key) -> Counter[str]:
    """Kernels of the entry computation, each under ``key(op, rest of its line)`` (see
    ``kernel_launches`` for what counts and how loops and branches do)."""
    computations: dict[str, list[tuple[str, str]]] = {}
    entry, current = None, None
    for line in hlo_text.splitlines():
        if line.endswith("{") and (match := _COMPUTATION.match(line)):
            current = computations.setdefault(match.group(1), [])
            entry = match.group(1) if line.startswith("ENTRY") else entry
        elif current is not None and (match := _INSTRUCTION.match(line)):
            current.append((match.group(1), match.group(2)))

    def count(name: str) -> Counter[str]:
        total: Counter[str] = Counter()
        for op, rest in computations.get(name, []):
            if op == "while":
                trips = re.search(r'"known_trip_count":\{"n":"(\d+)"', rest)
                body = count(re.search(r"body=%?([\w.\-]+)", rest).group(1))
                total.update({k: v * (int(trips.group(1)) if trips else 1) for k, v in body.items()})
            elif op == "conditional":
                branches = re.findall(r"%([\w.\-]+)", rest.split("computations=")[-1])
                counts = [count(b) for b in branches if b in computations]
                total.update(max(counts, key=lambda c: sum(c.values()), default=Counter()))
            elif op == "call":
                total.update(count(re.search(r"to_apply=%?([\w.\-]+)", rest).group(1)))
            elif op not in NO_KERNEL:
                total[key(op, rest)] += 1
        return total

    return count(entry) if entry else Counter()


def _kind(op: str, rest: str) -> str:
    if op == "custom-call":
        target = re.search(r'custom_call_target="([^"]+)"', rest)
        return f"custom-call:{target.group(1) if target else '?'}"
    if op == "fusion":
        backend = re.search(r'"fusion_backend_config":\{"kind":"([^"]+)"', rest)
        kind = re.search(r"kind=(k\w+)", rest)
        return f"fusion:{backend.group(1) if backend else kind.group(1) if kind else '?'}"
    return op
