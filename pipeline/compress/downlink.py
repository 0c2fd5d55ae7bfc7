"""Downlink: per-frame settings that fit a data budget, and packet loss on the link.

Budget allocation (greedy, by priority): every frame starts at the cheapest setting of the ladder
(ordered best quality first); if even that exceeds the budget, the lowest-priority frames are not
sent. Then, in priority order, each frame is upgraded to the best setting that still fits. Priority
``closest_approach`` ranks frames by distance (nearest first), ``uniform`` by frame order.

Packet loss: a codestream is cut into fixed-size packets; each is lost independently with
probability p, or by a two-state Gilbert-Elliott chain (Gilbert 1960, Elliott 1963) with
transition probabilities p(G->B), p(B->G) and loss probabilities in each state, started from its
stationary distribution for every frame (frames are independent, seeded by (seed, frame)). Lost
packets are zero-filled at their place; a stream that then fails to decode is reported lost.
"""

from __future__ import annotations

import numpy as np


def allocate(sizes: np.ndarray, priority: np.ndarray, budget_bytes: float) -> tuple[np.ndarray, list[str]]:
    """Choose a ladder index per frame (-1 = not sent).

    Parameters
    ----------
    sizes : (frames, settings) array
        Bytes of each frame at each setting, settings ordered from best to cheapest.
    priority : (frames,) array
        Rank of each frame, 0 = most important.
    budget_bytes : float
        Total budget.
    """
    frames, settings = sizes.shape
    choice = np.full(frames, settings - 1)
    order = np.argsort(priority, kind="stable")
    notes = []
    spent = float(sizes[np.arange(frames), choice].sum())
    for k in order[::-1]:  # drop the least important frames until the cheapest settings fit
        if spent <= budget_bytes:
            break
        spent -= sizes[k, choice[k]]
        choice[k] = -1
    dropped = int((choice < 0).sum())
    if dropped:
        notes.append(f"{dropped} frames not sent: even the cheapest setting exceeds the budget")
    for k in order:  # upgrade in priority order
        if choice[k] < 0:
            continue
        for s in range(settings):
            extra = sizes[k, s] - sizes[k, choice[k]]
            if extra <= 0 or spent + extra <= budget_bytes:
                if s < choice[k]:
                    spent += extra
                    choice[k] = s
                break
    return choice, notes


def lost_packets(n_packets: int, model: str, rng: np.random.Generator, p_loss: float = 0.0,
                 p_good_to_bad: float = 0.0, p_bad_to_good: float = 1.0, loss_good: float = 0.0,
                 loss_bad: float = 1.0) -> np.ndarray:
    """Boolean mask of lost packets under the chosen loss model."""
    if model == "none" or n_packets == 0:
        return np.zeros(n_packets, dtype=bool)
    if model == "independent":
        return rng.random(n_packets) < p_loss
    total = p_good_to_bad + p_bad_to_good
    bad = rng.random() < (p_good_to_bad / total if total > 0 else 0.0)
    lost = np.zeros(n_packets, dtype=bool)
    draws = rng.random((n_packets, 2))
    for i in range(n_packets):
        lost[i] = draws[i, 0] < (loss_bad if bad else loss_good)
        bad = (draws[i, 1] >= p_bad_to_good) if bad else (draws[i, 1] < p_good_to_bad)
    return lost


def transmit(data: bytes, packet_bytes: int, lost: np.ndarray) -> bytes:
    """The stream as received: lost packets zero-filled in place."""
    buf = bytearray(data)
    for i in np.flatnonzero(lost):
        start = int(i) * packet_bytes
        buf[start:start + packet_bytes] = bytes(len(buf[start:start + packet_bytes]))
    return bytes(buf)
