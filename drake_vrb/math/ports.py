"""Reading vector ports without copies.

``InputPort.Eval(context)`` returns a fresh numpy copy of the vector, converted entry by entry:
about 6 ns per entry on the development machine (0.6 ms for the 20 N = 100,000 flat outputs of
5000 quads), whereas ``EvalBasicVector(context).get_value()`` is a read-only view of the cached
value for about 1 us whatever its size. The systems read their large inputs this way.
"""

from pydrake.systems.framework import Context_

# (looked up once: indexing a pydrake template costs about 8 us a call)
_CONTEXT = Context_[float]


def vector_view(port, context):
    """Read-only numpy view of the value of the vector-valued ``port`` in ``context`` (valid
    until the context changes; copy it to keep it). Object scalars (AutoDiffXd, Expression)
    cannot be viewed: for them this is ``port.Eval(context)``, a copy."""
    if isinstance(context, _CONTEXT):
        return port.EvalBasicVector(context).get_value()
    return port.Eval(context)
