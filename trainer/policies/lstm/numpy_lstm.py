"""The LSTM in numpy: the batch forward over windows, and an exact 50 Hz stepper ("staggered chains").

The trained network reads a window of the last ``W`` ticks **from a zero state** and answers with its
last hidden state. An LSTM stepped once per tick with its state carried over would see the whole
history instead: a different function, and not the one trained and tested. Re-running the window every
tick is exact but sequential: ``W`` dependent steps (numpy: 0.6–1.4 ms per tick, ``shared/MEASURED.md``;
torch with one thread 0.15 / 0.38 ms p50 / p99 and torch in the loop process).

The stepper here computes the same numbers at the cost of one *batched* step per tick. The window that
ends at tick ``t`` is a chain that started from zero at tick ``t - W + 1``; the chains for the next
``W - 1`` windows have already started. So it keeps ``W`` chains side by side, chain ``k`` having read
the last ``k`` ticks. Each tick every chain reads the new input in one ``(W, H) @ (H, 4H)`` product;
the chain that has read ``W`` ticks is the output, and its row restarts from zero as the newest chain.
Same arithmetic as the window forward, so it agrees with torch to float rounding (~1e-7), in ~50 µs.

After a reset the first input stands for the whole window (the dataset's padding): the chains are
seeded with the states after ``0 … W-1`` copies of it, computed once sequentially (~2 ms, first tick
only).
"""

from __future__ import annotations

import numpy as np

from trainer.policies.base import F32, F64, Tensors
from trainer.policies.lstm.configuration_lstm import LSTMConfig


def lstm_shapes(config: LSTMConfig, n_features: int) -> dict[str, tuple[int, ...]]:
    """The arrays a checkpoint of this LSTM holds (torch's names and layout: gates i, f, g, o)."""
    h = config.hidden
    return {
        "lstm.weight_ih": (4 * h, n_features),
        "lstm.weight_hh": (4 * h, h),
        "lstm.bias_ih": (4 * h,),
        "lstm.bias_hh": (4 * h,),
        "head.weight": (2, h),
        "head.bias": (2,),
    }


def _sigmoid(x: F32) -> F32:
    out: F32 = 0.5 * (1.0 + np.tanh(0.5 * x))  # one tanh instead of exp + divide
    return out


class NumpyLSTM:
    def __init__(self, config: LSTMConfig, tensors: Tensors, window: int, n_features: int) -> None:
        self.config = config
        self.window = window
        self.n_features = n_features
        self.hidden = config.hidden
        self.w_ih_t = np.ascontiguousarray(tensors["lstm.weight_ih"].T, dtype=np.float32)
        self.w_hh_t = np.ascontiguousarray(tensors["lstm.weight_hh"].T, dtype=np.float32)
        self.bias = (tensors["lstm.bias_ih"] + tensors["lstm.bias_hh"]).astype(np.float32)
        self.head_t = np.ascontiguousarray(tensors["head.weight"].T, dtype=np.float32)
        self.head_b = tensors["head.bias"].astype(np.float32)

    def cell(self, gates: F32, c: F32) -> tuple[F32, F32]:
        """One LSTM update from pre-activations ``gates`` (``(..., 4H)``) and cell state ``c``."""
        h = self.hidden
        i = _sigmoid(gates[..., :h])
        f = _sigmoid(gates[..., h : 2 * h])
        g = np.tanh(gates[..., 2 * h : 3 * h])
        o = _sigmoid(gates[..., 3 * h :])
        c_new = f * c + i * g
        return o * np.tanh(c_new), c_new

    def predict(self, windows: F32) -> F64:
        x = np.asarray(windows, dtype=np.float32)
        n = len(x)
        projected = x @ self.w_ih_t + self.bias  # (n, W, 4H): the input part of every step at once
        h = np.zeros((n, self.hidden), dtype=np.float32)
        c = np.zeros((n, self.hidden), dtype=np.float32)
        for k in range(x.shape[1]):
            h, c = self.cell(projected[:, k] + h @ self.w_hh_t, c)
        out: F64 = (h @ self.head_t + self.head_b).astype(np.float64)
        return out

    def stepper(self) -> StaggeredLSTMStepper:
        return StaggeredLSTMStepper(self)


class StaggeredLSTMStepper:
    """Per tick, the output of :meth:`NumpyLSTM.predict` over the window ending at this tick.

    Written for a cold CPU: a 50 Hz loop finds the caches cold every tick (measured on this project's
    VM: 44 µs a step back to back, 164 µs after the 20 ms sleep between ticks), and then the cost is
    the number of numpy calls and fresh arrays, not the arithmetic. So the gates are reordered
    ``(i, f, o, g)`` and the sigmoid gates' weights halved once at load: one ``tanh`` over all four
    gates, then ``0.5 * t + 0.5`` on the first three is their sigmoid (halving is exact in binary
    floating point, so this is the same number as ``0.5 * (1 + tanh(0.5 * x))``), and every step
    works in place in preallocated buffers: ten numpy calls, no allocation.
    """

    def __init__(self, model: NumpyLSTM) -> None:
        self._m = model
        w, hidden = model.window, model.hidden
        h = hidden
        order = np.r_[0 : 2 * h, 3 * h : 4 * h, 2 * h : 3 * h]  # (i, f, g, o) -> (i, f, o, g)
        scale = np.ones(4 * h, dtype=np.float32)
        scale[: 3 * h] = 0.5
        self._w_ih = np.ascontiguousarray(model.w_ih_t[:, order] * scale)
        self._w_hh = np.ascontiguousarray(model.w_hh_t[:, order] * scale)
        self._bias = np.ascontiguousarray(model.bias[order] * scale)
        self._h = np.zeros((w, hidden), dtype=np.float32)
        self._c = np.zeros((w, hidden), dtype=np.float32)
        self._gates = np.empty((w, 4 * h), dtype=np.float32)
        self._ig = np.empty((w, hidden), dtype=np.float32)
        self._p = np.empty(4 * h, dtype=np.float32)
        self._oldest = 0
        """Row of the chain that has read ``W - 1`` ticks (it completes a window on the next tick)."""
        self._started = False

    def reset(self) -> None:
        self._started = False

    def step(self, x: F32) -> F64:
        m = self._m
        if not self._started:
            return self._seed(np.asarray(x, dtype=np.float32) @ m.w_ih_t + m.bias)
        h, c, gates, ig, p = self._h, self._c, self._gates, self._ig, self._p
        hidden = m.hidden
        np.matmul(np.asarray(x, dtype=np.float32), self._w_ih, out=p)
        p += self._bias
        np.matmul(h, self._w_hh, out=gates)
        gates += p
        np.tanh(gates, out=gates)
        sig = gates[:, : 3 * hidden]
        sig *= 0.5
        sig += 0.5  # i, f, o: sigmoids now
        np.multiply(gates[:, :hidden], gates[:, 3 * hidden :], out=ig)  # i * g
        c *= gates[:, hidden : 2 * hidden]  # f * c
        c += ig
        np.tanh(c, out=h)
        h *= gates[:, 2 * hidden : 3 * hidden]  # o * tanh(c)
        r = self._oldest
        out = h[r] @ m.head_t + m.head_b
        h[r] = 0.0  # that chain is done: it restarts as the newest one
        c[r] = 0.0
        self._oldest = (r + 1) % m.window
        result: F64 = out.astype(np.float64)
        return result

    def _seed(self, p: F32) -> F64:
        m = self._m
        w = m.window
        h = np.zeros(m.hidden, dtype=np.float32)
        c = np.zeros(m.hidden, dtype=np.float32)
        states = [(h, c)]
        for _ in range(w):
            h, c = m.cell(p + h @ m.w_hh_t, c)
            states.append((h, c))
        self._oldest = 0
        for j in range(w):  # row j holds the chain that has read W - 1 - j copies of the first input
            self._h[j], self._c[j] = states[w - 1 - j]
        self._started = True
        return (states[w][0] @ m.head_t + m.head_b).astype(np.float64)


__all__ = ["NumpyLSTM", "StaggeredLSTMStepper", "lstm_shapes"]
