"""The PyTensor Op that runs the JAX simulator inside a PyMC model: :class:`ProgrammeOp`.

Part of :mod:`bayesgran.inference.triaxial` (see its docstring for the model)."""

from __future__ import annotations

from ..._jax import jax
import numpy as np
import pytensor.tensor as pt
from pytensor.graph.basic import Apply
from pytensor.graph.op import Op

from ..triaxial_spec import TriaxialSpec
from .programme import Programme
from .simulator import make_reverse_value, make_simulator, make_value, make_vjp


_COUNTS = {"simulations": 0, "failures": 0}
"""Simulations run and failed in this process (per-draw deltas go to sample_stats)."""


def failure_counts() -> dict[str, int]:
    """A copy of this process's simulation counters."""
    return dict(_COUNTS)


class ProgrammeOp(Op):
    """PyTensor Op: free parameters -> (y, failed) of :func:`make_value`.

    Its gradient is ``J^T g`` from :class:`ProgrammeVJPOp` (reverse mode), so a graph
    that only needs the value (the optimiser's line search, importance weights) runs
    the forward programme alone, and a gradient costs about 5x the forward programme
    whatever the number of free parameters; :class:`ProgrammeJacobianOp` gives ``J``
    itself (forward mode) where it is wanted. ``b_lambda``: y has the third channel
    B_lambda. Pickled (to the chain processes) as its programme and spec, rebuilt on
    arrival.
    """

    __props__ = ("key", "b_lambda")

    def __init__(self, prog: Programme, spec: TriaxialSpec, key: int, b_lambda: bool = False):
        self.prog, self.spec, self.key, self.b_lambda = prog, spec, key, b_lambda
        self.simulate = make_simulator(prog, spec, b_lambda)
        self.value = jax.jit(make_value(prog, spec, b_lambda))
        self.out_shape = (3 if b_lambda else 2,) + prog.mask.shape
        self.n_free = len(spec.free_in_order)
        self.jacobian = ProgrammeJacobianOp(self)
        self.vjp = ProgrammeVJPOp(self)

    def make_node(self, x):
        x = pt.as_tensor_variable(x).astype("float64")
        outs = [pt.tensor(dtype="float64", shape=self.out_shape), pt.dscalar()]
        return Apply(self, [x], outs)

    def perform(self, node, inputs, output_storage):
        y, failed = self.value(inputs[0])
        failed = float(failed)
        _COUNTS["simulations"] += 1
        _COUNTS["failures"] += int(failed > 0)
        output_storage[0][0] = np.asarray(y)
        output_storage[1][0] = np.asarray(failed)

    def grad(self, inputs, output_grads):
        from pytensor.gradient import DisconnectedType

        g = output_grads[0]
        if isinstance(g.type, DisconnectedType):  # only `failed` is used downstream
            return [pt.zeros_like(inputs[0])]
        return [self.vjp(inputs[0], g)]

    def connection_pattern(self, node):
        return [[True, False]]  # y depends on x; failed carries no gradient

    def __reduce__(self):  # pickled to the chain processes: rebuild from the function
        return (ProgrammeOp, (self.prog, self.spec, self.key, self.b_lambda))


class ProgrammeJacobianOp(Op):
    """PyTensor Op: free parameters -> J = dy/dx of a :class:`ProgrammeOp` (forward mode,
    :func:`make_simulator`; 0 where a simulation failed or J is not finite)."""

    __props__ = ("key", "b_lambda")

    def __init__(self, value_op: ProgrammeOp):
        self.value_op, self.key, self.b_lambda = value_op, value_op.key, value_op.b_lambda
        self.jitted = jax.jit(value_op.simulate)

    def make_node(self, x):
        x = pt.as_tensor_variable(x).astype("float64")
        shape = self.value_op.out_shape + (self.value_op.n_free,)
        return Apply(self, [x], [pt.tensor(dtype="float64", shape=shape)])

    def perform(self, node, inputs, output_storage):
        output_storage[0][0] = np.asarray(self.jitted(inputs[0])[2])

    def __reduce__(self):
        op = self.value_op
        return (_jacobian_op, (op.prog, op.spec, op.key, op.b_lambda))


def _jacobian_op(prog, spec, key, b_lambda):
    return ProgrammeOp(prog, spec, key, b_lambda).jacobian


class ProgrammeVJPOp(Op):
    """PyTensor Op: (free parameters x, cotangent g of y) -> ``J^T g`` of a
    :class:`ProgrammeOp`, by the discrete adjoint (:func:`make_vjp`; 0 where a
    simulation failed)."""

    __props__ = ("key", "b_lambda")

    def __init__(self, value_op: ProgrammeOp):
        self.value_op, self.key, self.b_lambda = value_op, value_op.key, value_op.b_lambda
        self.jitted = jax.jit(make_vjp(value_op.prog, value_op.spec, value_op.b_lambda))

    def make_node(self, x, g):
        x = pt.as_tensor_variable(x).astype("float64")
        g = pt.as_tensor_variable(g).astype("float64")
        return Apply(self, [x, g], [pt.tensor(dtype="float64", shape=(self.value_op.n_free,))])

    def perform(self, node, inputs, output_storage):
        output_storage[0][0] = np.asarray(self.jitted(*inputs))

    def __reduce__(self):
        op = self.value_op
        return (_vjp_op, (op.prog, op.spec, op.key, op.b_lambda))


def _vjp_op(prog, spec, key, b_lambda):
    return ProgrammeOp(prog, spec, key, b_lambda).vjp


try:  # numpyro (through pm.sample) translates the graph to JAX
    from pytensor.link.jax.dispatch import jax_funcify

    @jax_funcify.register(ProgrammeOp)
    def _programme_op_jax(op, **_):
        value = make_reverse_value(op.prog, op.spec, op.b_lambda)

        def run(x):
            y, failed = value(x)            # reverse mode: J^T g by the discrete adjoint
            jax.debug.callback(_count_jax, failed)
            return y, failed

        return run

    @jax_funcify.register(ProgrammeJacobianOp)
    def _jacobian_op_jax(op, **_):
        return lambda x: op.value_op.simulate(x)[2]

    @jax_funcify.register(ProgrammeVJPOp)
    def _vjp_op_jax(op, **_):
        return make_vjp(op.value_op.prog, op.value_op.spec, op.value_op.b_lambda)
except ImportError:  # pragma: no cover - PyTensor without its JAX backend
    pass


def _count_jax(failed):
    _COUNTS["simulations"] += 1
    _COUNTS["failures"] += int(np.asarray(failed) > 0)
