"""Seeded Gaussian noise as a function of time: the samples of tick k are numpy's Philox
counter-based generator keyed by (seed, stream) at counter k, so a seed reproduces a run, the
noise needs no state in the Context, and any tick's samples can be recomputed in any order.

Drake's ``RandomSource`` would do the same job with its state in the Context; measured on the
development machine it takes about 74 ns a sample (0.13 ms an update of 1800 samples, what a
tick of 200 quads' full onboard estimate needs), five times numpy's ziggurat on Philox
(13 ns), which here draws a block of ticks at once.
"""

import numpy as np
from pydrake.systems.framework import LeafSystem

from drake_vrb.math.checks import check_positive

# Samples drawn per block of ticks (a block's ticks share one generator).
BLOCK_SAMPLES = 1 << 18


class NoiseStream:
    """Standard normal samples ``(size,)`` per tick of a seeded stream.

    ``samples(tick)`` is a pure function of ``(seed, stream, tick)``: tick k is row ``k % B`` of
    the ``(B, size)`` block drawn from ``Philox(key=(seed, stream), counter=(0, k // B, 0,
    0))`` (blocks never share counters). The last block is cached.
    """

    def __init__(self, seed, stream, size):
        self.key = (int(seed) << 16) | int(stream)
        self.size = int(size)
        self.block_ticks = max(1, BLOCK_SAMPLES // max(self.size, 1))
        self._block = (None, None)

    def samples(self, tick):
        block, row = divmod(int(tick), self.block_ticks)
        if self._block[0] != block:
            generator = np.random.Generator(np.random.Philox(key=self.key, counter=[0, block, 0, 0]))
            values = generator.standard_normal((self.block_ticks, self.size))
            values.setflags(write=False)
            self._block = (block, values)
        return self._block[1][row]


class GaussianNoise(LeafSystem):
    """Standard normal samples, new every ``period`` s, from a seeded :class:`NoiseStream`.

    .. pydrake_system::

        name: GaussianNoise
        output_ports:
        - noise

    ``noise`` (size): the samples of tick ``floor(t / period)`` (held between ticks), a function
    of the time alone.

    Args:
        size: samples per tick.
        period: s.
        seed, stream: the stream's key (e.g. ``environment.seed`` and one number per source).
    """

    def __init__(self, size, period, seed, stream):
        super().__init__()
        self.period = check_positive(period, "GaussianNoise period")
        self.stream = NoiseStream(seed, stream, size)
        self._port = self.DeclareVectorOutputPort("noise", self.stream.size, self._calc, {self.time_ticket()})

    def get_noise_output_port(self):
        return self._port

    def _calc(self, context, output):
        output.SetFromVector(self.stream.samples(int(np.floor(context.get_time() / self.period + 1e-9))))
