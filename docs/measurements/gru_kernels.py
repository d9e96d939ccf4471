# Microbenchmark of GRU kernels over u_t (issue 10); output in gru_kernels.txt. Not part of the package.
import time, numpy as np, torch as th
from torch import nn
from darom.delay.channel import DelayChannel
from darom.delay.specs import sample_delays
th.set_num_threads(1)
def omegas(n, K=20, seed=0):
    d = sample_delays("uniform", n, K, seed)
    ch = DelayChannel(K); ch.reset(np.zeros(1)); out=[]
    for k in range(n):
        p = ch.step(np.zeros(1), int(d[k])); out.append(ch.t - p.index)
    return np.array(out)
om = omegas(20000); print("mean omega", om.mean(), (om>=10).mean())
cell = nn.GRUCell(2, 64)
K=20
def make_u(B):
    w = om[np.random.randint(0, len(om), B)]
    u = th.randn(B, K, 2)
    for i in range(B): u[i, w[i]:] = 0
    return u
def cell_loop(u):
    batch, k, _ = u.shape
    steps = th.arange(1, k + 1)
    live_len = ((u != 0).any(dim=-1) * steps).amax(dim=1)
    live_len, order = th.sort(live_len, descending=True)
    seq = th.cat([u.new_zeros(1, k, u.shape[-1]), th.flip(u[order], dims=(1,))])
    n_rows = (1 + (live_len[None, :] >= (k - steps + 1)[:, None]).sum(dim=1)).tolist()
    h = u.new_zeros(1, 64)
    for s, n in enumerate(n_rows):
        if n > h.shape[0]:
            h = th.cat([h, h[:1].expand(n - h.shape[0], -1)])
        h = cell(seq[:n, s], h)
    h = th.cat([h[1:], h[:1].expand(batch + 1 - h.shape[0], -1)])
    inverse = th.empty_like(order); inverse[order] = th.arange(batch)
    return h[inverse]
from torch.nn.utils.rnn import pack_padded_sequence
def packed(u):
    B, k, _ = u.shape
    steps = th.arange(1, k + 1)
    L = ((u != 0).any(dim=-1) * steps).amax(dim=1)
    Le = L.clamp(min=1)
    w = [cell.weight_ih, cell.weight_hh, cell.bias_ih, cell.bias_hh]
    # h_zero[s]: state after s zero steps
    z = u.new_zeros(1, k, u.shape[-1])
    hz_seq, _ = th._VF.gru(z, u.new_zeros(1, 1, 64), w, True, 1, 0.0, False, False, True)
    hz = th.cat([u.new_zeros(1, 64), hz_seq[0]])  # (k+1, 64): hz[s]
    h0 = hz[k - Le].unsqueeze(0)  # (1,B,64)
    # live part oldest->newest: flip(u[:, :Le]) -> row i: u[i, Le-1], ..., u[i, 0]
    idx = (Le[:, None] - 1 - th.arange(k)[None, :]).clamp(min=0)
    seq = th.gather(u, 1, idx[..., None].expand(-1, -1, u.shape[-1]))
    p = pack_padded_sequence(seq, Le, batch_first=True, enforce_sorted=False)
    h0s = h0[:, p.sorted_indices]
    out, hn = th._VF.gru(p.data, p.batch_sizes, h0s, w, True, 1, 0.0, True, False)
    return hn[0][p.unsorted_indices]
def full(u):
    w = [cell.weight_ih, cell.weight_hh, cell.bias_ih, cell.bias_hh]
    out, hn = th._VF.gru(u.flip(1), u.new_zeros(1, u.shape[0], 64), w, True, 1, 0.0, True, False, True)
    return hn[0]
for B in (128, 512):
    u = make_u(B)
    a, b, c = cell_loop(u), packed(u), full(u)
    print(B, (a-b).abs().max().item(), (a-c).abs().max().item())
    for name, f in [("cell", cell_loop), ("packed", packed), ("full", full)]:
        for bw in (False, True):
            t=time.perf_counter(); n=50
            for _ in range(n):
                h = f(u)
                if bw: h.sum().backward()
            print(B, name, "bwd" if bw else "fwd", round((time.perf_counter()-t)/n*1e3, 3), "ms")
def cell_live(u):
    B, k, _ = u.shape
    steps = th.arange(1, k + 1)
    L = ((u != 0).any(dim=-1) * steps).amax(dim=1)
    L, order = th.sort(L, descending=True)
    w = [cell.weight_ih, cell.weight_hh, cell.bias_ih, cell.bias_hh]
    hz_seq, _ = th._VF.gru(u.new_zeros(1, k, u.shape[-1]), u.new_zeros(1, 1, 64), w, True, 1, 0.0, False, False, True)
    hz = th.cat([u.new_zeros(1, 64), hz_seq[0]])  # hz[s]
    Ls = L.tolist()
    maxL = Ls[0]
    seq = th.flip(u[order, :maxL], dims=(1,))  # oldest live first: step j <-> global step k - maxL + j
    # rows active at local step j: L >= maxL - j
    counts = [sum(1 for l in Ls if l >= maxL - j) for j in range(maxL)] if maxL else []
    h = hz[k - maxL].expand(counts[0], -1) if maxL else None
    for j, n in enumerate(counts):
        if n > h.shape[0]:
            h = th.cat([h, hz[k - maxL + j].expand(n - h.shape[0], -1)])
        h = cell(seq[:n, j], h)
    n_done = h.shape[0] if maxL else 0
    h = th.cat([h, hz[k].expand(B - n_done, -1)]) if maxL else hz[k].expand(B, -1)
    inverse = th.empty_like(order); inverse[order] = th.arange(B)
    return h[inverse]
print("---")
for B in (128, 512):
    u = make_u(B)
    print(B, (cell_loop(u)-cell_live(u)).abs().max().item())
    for name, f in [("cell", cell_loop), ("live", cell_live)]:
        for bw in (False, True):
            t=time.perf_counter(); n=50
            for _ in range(n):
                h = f(u)
                if bw: h.sum().backward()
            print(B, name, "bwd" if bw else "fwd", round((time.perf_counter()-t)/n*1e3, 3), "ms")
        with th.no_grad():
            t=time.perf_counter(); n=50
            for _ in range(n): h = f(u)
            print(B, name, "nograd", round((time.perf_counter()-t)/n*1e3, 3), "ms")
