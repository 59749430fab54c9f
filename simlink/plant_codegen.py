"""Fast plant kernels generated from the one readable plant (:func:`simlink.dynamics.state_derivative`).

The plant is written once, as plain arithmetic on floats or arrays. Its fast forms (one vehicle
for the lockstep simulator, the fused batch kernel for :mod:`autopilot.tuning.batch_eval`) are
not written by hand: this module runs the readable function on symbols, which records every
floating-point operation it performs as a node of an expression graph, in the source's own
operation order, and compiles that graph to straight-line Python.

Why the generated code gives the readable code's results bit for bit: each node is one IEEE-754
operation (``+ - * /``, negation, sin, cos, sqrt) on the same operands as in the source, so the
expression trees are the same; only *when* independent nodes are evaluated changes, which
cannot change a value. The graph transformations used are all exact:

* common subexpressions (the same operation on the same operands) are computed once;
* nodes that depend on the plant constants only (``l * b``, ``Iy - Iz``, ``1 / tau``) are
  computed once per plant, with the same operands;
* nodes no output needs are dropped (the batch kernel keeps 12 of the 16 states);
* the one rewrite that is not a pure re-scheduling, ``x + ABSENT → x``, applies only where the
  caller traces with :data:`ABSENT`, i.e. where no disturbance input exists at all (never for
  the SITL, which always adds its wrench).

``python -m simlink.plant_codegen`` prints the generated sources.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence

import numpy as np

_BINARY = {"add": "+", "sub": "-", "mul": "*", "div": "/"}
_UNARY_MATH = {"sin", "cos", "sqrt"}
_UFUNC = {"add": "add", "sub": "subtract", "mul": "multiply", "div": "divide", "neg": "negative",
          "sin": "sin", "cos": "cos", "sqrt": "sqrt"}


class _Absent:
    """An input that does not exist: ``x + ABSENT`` is ``x`` (traced only, never evaluated)."""

    def __repr__(self) -> str:
        return "ABSENT"


ABSENT = _Absent()


class Graph:
    """The operations a traced function performed, in order; node i's operands are earlier nodes
    (ints) or float literals (``("k", value)``)."""

    def __init__(self):
        self.ops: list[tuple] = []         # (op, operands...) or ("in", name, group)
        self._memo: dict[tuple, int] = {}
        self.deps: list[frozenset] = []    # the input groups each node depends on

    def input(self, name: str, group: str) -> Sym:
        self.ops.append(("in", name, group))
        self.deps.append(frozenset((group,)))
        return Sym(self, len(self.ops) - 1)

    def _operand(self, value):
        if isinstance(value, Sym):
            if value.graph is not self:
                raise ValueError("symbols of two graphs mixed")
            return value.index
        if isinstance(value, (int, float)) and not isinstance(value, bool):
            # repr keeps 0.0 and -0.0 apart (they are == and hash alike)
            return ("k", repr(float(value)))
        raise TypeError(f"cannot trace an operand of type {type(value).__name__}")

    def apply(self, op: str, *operands) -> Sym:
        args = tuple(self._operand(v) for v in operands)
        key = (op, *args)
        index = self._memo.get(key)
        if index is None:
            self.ops.append(key)
            self.deps.append(frozenset().union(*(self.deps[a] for a in args if isinstance(a, int))))
            index = self._memo[key] = len(self.ops) - 1
        return Sym(self, index)


class Sym:
    """A traced value: arithmetic on it records a node of its :class:`Graph`."""

    __slots__ = ("graph", "index")

    def __init__(self, graph: Graph, index: int):
        self.graph, self.index = graph, index

    def __add__(self, other):
        return self if other is ABSENT else self.graph.apply("add", self, other)

    def __radd__(self, other):
        return self if other is ABSENT else self.graph.apply("add", other, self)

    def __neg__(self):
        return self.graph.apply("neg", self)

    def __bool__(self):
        raise TypeError("a traced function may not branch on a traced value")


def _binary(op: str, reflected: bool):
    if reflected:
        return lambda self, other: self.graph.apply(op, other, self)
    return lambda self, other: self.graph.apply(op, self, other)


for _name, _op in (("sub", "sub"), ("mul", "mul"), ("truediv", "div")):
    setattr(Sym, f"__{_name}__", _binary(_op, False))
    setattr(Sym, f"__r{_name}__", _binary(_op, True))
del _name, _op


class SymbolicMath:
    """The ``xp`` namespace of a traced call: sin, cos and sqrt record nodes."""

    @staticmethod
    def sin(v):
        return v.graph.apply("sin", v)

    @staticmethod
    def cos(v):
        return v.graph.apply("cos", v)

    @staticmethod
    def sqrt(v):
        return v.graph.apply("sqrt", v)


def _needed(graph: Graph, outputs: Sequence[int]) -> list[bool]:
    """Which nodes some output depends on."""
    need = [False] * len(graph.ops)
    for o in outputs:
        need[o] = True
    for i in range(len(graph.ops) - 1, -1, -1):
        if need[i] and graph.ops[i][0] != "in":
            for a in graph.ops[i][1:]:
                if isinstance(a, int):
                    need[a] = True
    return need


def _literal(arg) -> str:
    text = arg[1]
    return f"({text})" if text.startswith("-") else text


# --------------------------------------------------------------------------- scalar code
class _ScalarEmitter:
    """Straight-line Python for floats: a node used once is written into its user's expression
    (fully parenthesized: the same tree), any other into a local."""

    def __init__(self, graph: Graph, names: dict[int, str]):
        self.graph, self.names = graph, names
        self.uses = [0] * len(graph.ops)

    def count_uses(self, nodes: Sequence[int], named: Sequence[int], returned: Sequence[int]) -> None:
        for i in nodes:
            for a in self.graph.ops[i][1:]:
                if isinstance(a, int):
                    self.uses[a] += 1
        for r in named:                # values another function reads
            self.uses[r] += 2
        for r in returned:
            self.uses[r] += 1

    def ref(self, arg, inline: dict[int, str]) -> str:
        if not isinstance(arg, int):
            return _literal(arg)
        return inline.pop(arg) if arg in inline else self.names[arg]

    def lines(self, nodes: Sequence[int], indent: str) -> list[str]:
        out = []
        inline = self.inline = {}
        for i in nodes:
            op, *args = self.graph.ops[i]
            refs = [self.ref(a, inline) for a in args]
            if op in _BINARY:
                expr = f"({refs[0]} {_BINARY[op]} {refs[1]})"
            elif op == "neg":
                expr = f"(-{refs[0]})"
            else:
                expr = f"_{op}({refs[0]})"
            if self.uses[i] == 1:
                inline[i] = expr
            else:
                name = self.names.setdefault(i, f"t{i}")
                out.append(f"{indent}{name} = {expr[1:-1] if expr.startswith('(') else expr}")
        return out

    def returned(self, nodes: Sequence[int]) -> str:
        """The returned values (the last ones inlined), checking nothing else was left."""
        refs = ", ".join(self.ref(i, self.inline) for i in nodes)
        if self.inline:
            raise AssertionError("an inlined value was never used")
        return refs


def scalar_rk4_source(rk4: Callable, const_fields: Sequence[str], state_names: Sequence[str]) -> str:
    """Source of ``build(consts) -> (first_stage, step)`` for one vehicle, traced from ``rk4``.

    ``rk4(state, rotor_cmd, const, dt_s, wrench, xp)`` returns the next state as a list (the
    readable RK4 of the readable derivative). ``first_stage(state, dt_s, wrench)`` computes
    every node of the step that does not need the rotor command (the first stage's
    accelerations, and the second and third stages' attitudes and their sines and cosines,
    which follow from the first stage's rates and dt alone), which the simulator evaluates
    while it waits for the command; ``step(state, rotor_cmd, dt_s, wrench, ahead=None)`` the
    rest (``ahead``: ``first_stage``'s result for the same state, dt and wrench).
    """
    g = Graph()
    state = [g.input(n, "state") for n in state_names]
    cmd = [g.input(f"c{i + 1}", "cmd") for i in range(4)]
    const = {f: g.input(f, "const") for f in const_fields}
    dt = g.input("dt_s", "dt")
    wrench = [g.input(f"f{i}", "wrench") for i in range(4)]

    class Const:
        def __getattr__(self, name):
            return const[name]
    outputs = [s.index for s in rk4(state, cmd, Const(), dt, wrench, SymbolicMath)]
    need = _needed(g, outputs)
    names = {i: op[1] for i, op in enumerate(g.ops) if op[0] == "in"}
    computed = [i for i, op in enumerate(g.ops) if need[i] and op[0] != "in"]
    hoisted = [i for i in computed if g.deps[i] <= {"const"}]
    ahead = [i for i in computed if i not in hoisted
             and g.deps[i] <= {"const", "state", "wrench", "dt"}]
    rest = [i for i in computed if i not in hoisted and i not in ahead]
    ahead_set = set(ahead)
    handed = sorted({a for i in rest for a in g.ops[i][1:] if a in ahead_set}
                    | {o for o in outputs if o in ahead_set})
    for n, i in enumerate(hoisted):
        names[i] = f"k{n}"
    for n, i in enumerate(handed):
        names[i] = f"p{n}"
    emit = _ScalarEmitter(g, names)
    emit.count_uses(computed, handed + hoisted, outputs)
    state_args = ", ".join(state_names)
    src = ["def build(consts, _sin=math.sin, _cos=math.cos, _sqrt=math.sqrt):",
           f"    ({', '.join(const_fields)}{',' if const_fields else ''}) = consts"]
    src += emit.lines(hoisted, "    ")
    src += ["", "    def first_stage(state, dt_s, wrench=(0.0, 0.0, 0.0, 0.0)):",
            f"        {state_args} = state", "        f0, f1, f2, f3 = wrench"]
    src += emit.lines(ahead, "        ")
    src += [f"        return ({emit.returned(handed)}{',' if handed else ''})", "",
            "    def step(state, rotor_cmd, dt_s, wrench=(0.0, 0.0, 0.0, 0.0), ahead=None):",
            f"        {state_args} = state", "        c1, c2, c3, c4 = rotor_cmd",
            "        f0, f1, f2, f3 = wrench",
            f"        ({''.join(names[i] + ', ' for i in handed)}) = first_stage(state, dt_s, wrench) "
            "if ahead is None else ahead"]
    src += emit.lines(rest, "        ")
    src += [f"        return [{emit.returned(outputs)}]", "",
            "    return first_stage, step", ""]
    return "\n".join(src)


# --------------------------------------------------------------------------- numpy batch code
def batch_derivative_source(derivative: Callable, const_fields: Sequence[str],
                            state_names: Sequence[str], rows: Sequence[int],
                            wrench: bool) -> tuple[str, int]:
    """Source of ``build(plant_arrays) -> (consts, derivative)`` for the batch kernel, and the
    number of scratch rows it needs.

    The derivative is traced from ``derivative(state, rotor_cmd, const, wrench, xp)`` and kept
    for the state components ``rows`` only (the fused layout): its inputs are those rows of
    ``s`` (each an (N,) array), the commanded rotor speeds ``cmd`` (4, N) and ``wrench`` (4
    values, or traced as absent); it writes row j of ``k`` with the derivative of component
    ``rows[j]``. One numpy call per node, into preallocated scratch rows ``t`` reused as soon
    as a value is dead. ``cos_rows``: cos of those state rows (2, N) when the caller has them.
    """
    g = Graph()
    state = [g.input(n, "state") for n in state_names]
    cmd = [g.input(f"c{i}", "cmd") for i in range(4)]
    const = {f: g.input(f, "const") for f in const_fields}
    wr = [g.input(f"f{i}", "wrench") for i in range(4)] if wrench else [ABSENT] * 4

    class Const:
        def __getattr__(self, name):
            return const[name]
    derived = derivative(state, cmd, Const(), wr, SymbolicMath)
    outputs = [derived[r] for r in rows]
    out_index = [o.index if isinstance(o, Sym) else None for o in outputs]
    need = _needed(g, [o for o in out_index if o is not None])
    row_of = {state[r].index: j for j, r in enumerate(rows)}
    computed = [i for i, op in enumerate(g.ops) if need[i] and op[0] != "in"]
    hoisted = [i for i in computed if g.deps[i] <= {"const"}]
    hoisted_set = set(hoisted)
    names: dict[int, str] = {}
    for i, op in enumerate(g.ops):
        if op[0] == "in":
            name, group = op[1], op[2]
            names[i] = {"state": f"s[{row_of.get(i)}]", "cmd": f"cmd[{name[1:]}]",
                        "const": f"q.{name}", "wrench": f"wrench[{name[1:]}]"}[group]
    for n, i in enumerate(hoisted):
        names[i] = f"q.h{n}"
    # cos of state rows the caller may already have (batch_eval passes cos of roll and pitch)
    cos_nodes = [i for i in computed if g.ops[i][0] == "cos" and isinstance(g.ops[i][1], int)
                 and g.ops[g.ops[i][1]][0] == "in" and g.ops[g.ops[i][1]][2] == "state"]
    cos_rows = [row_of[g.ops[i][1]] for i in cos_nodes]
    if cos_rows and cos_rows != list(range(cos_rows[0], cos_rows[0] + len(cos_rows))):
        raise ValueError("the cos of state rows must be of consecutive rows")
    for n, i in enumerate(cos_nodes):
        names[i] = f"cos_rows[{n}]"
    body = [i for i in computed if i not in hoisted_set and i not in cos_nodes]
    last_use: dict[int, int] = {}
    for pos, i in enumerate(body):
        for a in g.ops[i][1:]:
            if isinstance(a, int):
                last_use[a] = pos
    out_row = {o: j for j, o in enumerate(out_index) if o is not None}
    free: list[int] = []
    scratch = 0
    lines = []
    for pos, i in enumerate(body):
        op, *args = g.ops[i]
        refs = [names[a] if isinstance(a, int) else _literal(a) for a in args]
        for a in args:     # operands dead after this node give their scratch row back
            if isinstance(a, int) and last_use.get(a) == pos and names[a].startswith("t["):
                free.append(int(names[a][2:-1]))
        if i in out_row:
            target = f"k[{out_row[i]}]"
        else:
            if free:
                slot = free.pop()
            else:
                slot, scratch = scratch, scratch + 1
            target = f"t[{slot}]"
        names[i] = target
        lines.append(f"        {_UFUNC[op]}({', '.join(refs)}, {target})")
    copies = [(j, row_of[o]) for j, o in enumerate(out_index) if o is not None and o in row_of]
    for j, r in copies:
        lines.append(f"        k[{j}][...] = s[{r}]")
    src = ["def build(q):"]
    for n, i in enumerate(hoisted):
        op, *args = g.ops[i]
        refs = [names[a] if isinstance(a, int) else _literal(a) for a in args]
        expr = (f"{refs[0]} {_BINARY[op]} {refs[1]}" if op in _BINARY else
                f"-{refs[0]}" if op == "neg" else f"np.{_UFUNC[op]}({refs[0]})")
        src.append(f"    q.h{n} = {expr}")
    first, count = (cos_rows[0], len(cos_rows)) if cos_rows else (0, 0)
    src += ["", "    def derivative(x, s, k, cmd, wrench, t, cos_rows, cos_out, "
            "add=np.add, subtract=np.subtract, multiply=np.multiply, divide=np.divide, "
            "negative=np.negative, sin=np.sin, cos=np.cos, sqrt=np.sqrt):",
            "        if cos_rows is None:" if count else "        pass",
            f"            cos_rows = cos(x[{first}:{first + count}], cos_out)" if count else ""]
    src += lines
    src += ["", "    return derivative", ""]
    return "\n".join(line for line in src if line != ""), scratch


def compile_source(source: str, label: str) -> dict:
    """Execute generated ``source`` in a fresh namespace (math and numpy available)."""
    namespace = {"math": math, "np": np}
    exec(compile(source, f"<generated: {label}>", "exec"), namespace)  # noqa: S102 (our own source)
    return namespace


if __name__ == "__main__":
    from simlink import dynamics
    print(dynamics.SCALAR_RK4_SOURCE)
    print(dynamics.FUSED_DERIVATIVE_SOURCE)
