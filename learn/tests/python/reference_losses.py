"""An independent PyTorch eager computation of one update's losses (shared/specs/fowm-algorithm.md
§2), written from the spec, on the weights and batch the Rust test saved. Prints the loss terms
and a few gradients as safetensors for the Rust side to compare.

Usage: reference_losses.py IN_DIR OUT.safetensors
IN_DIR holds model.safetensors, pi.safetensors, target.safetensors, batch.safetensors and
config.json (H, cameras, state, constants, the Q pairs).
"""
import json
import struct
import sys

import torch
import torch.nn.functional as F

DTYPES = {"F32": torch.float32, "F64": torch.float64, "I64": torch.int64}


def load(path):
    raw = open(path, "rb").read()
    n = struct.unpack("<Q", raw[:8])[0]
    header = json.loads(raw[8:8 + n])
    data = raw[8 + n:]
    out = {}
    for k, v in header.items():
        if k == "__metadata__":
            continue
        a, b = v["data_offsets"]
        t = torch.frombuffer(bytearray(data[a:b]), dtype=DTYPES[v["dtype"]]).reshape(v["shape"])
        out[k] = t.clone()
    return out


def save(path, tensors):
    header, blobs, off = {}, [], 0
    for k, t in tensors.items():
        # No numpy in the torch venv: the storage's bytes of a fresh contiguous copy.
        b = bytes(t.detach().to(torch.float32).contiguous().clone().untyped_storage())
        header[k] = {"dtype": "F32", "shape": list(t.shape), "data_offsets": [off, off + len(b)]}
        blobs.append(b)
        off += len(b)
    h = json.dumps(header).encode()
    h += b" " * ((8 - len(h) % 8) % 8)
    with open(path, "wb") as f:
        f.write(struct.pack("<Q", len(h)) + h + b"".join(blobs))


d = sys.argv[1]
cfg = json.load(open(f"{d}/config.json"))
W = {k: v.requires_grad_(True) for k, v in load(f"{d}/model.safetensors").items()}
P = {k: v.requires_grad_(True) for k, v in load(f"{d}/pi.safetensors").items()}
T = load(f"{d}/target.safetensors")
B = load(f"{d}/batch.safetensors")


def lin(w, x, p):
    return x @ w[p + ".weight"].T + w[p + ".bias"]


def ln(w, x, p):
    return F.layer_norm(x, (x.shape[-1],), w[p + ".weight"], w[p + ".bias"])


def mlp(w, x, p):
    x = F.mish(ln(w, lin(w, x, p + ".0"), p + ".ln0"))
    x = F.mish(ln(w, lin(w, x, p + ".1"), p + ".ln1"))
    return lin(w, x, p + ".2")


def qnet(w, x, p):
    x = torch.tanh(ln(w, lin(w, x, p + ".0"), p + ".ln0"))
    x = F.elu(lin(w, x, p + ".1"))
    return lin(w, x, p + ".2")


def encode(w, images, state):
    parts = []
    for i, x in enumerate(images):
        lead = x.shape[:-3]
        x = x.reshape(-1, *x.shape[-3:]) / 255.0
        p = f"encoder.image{i}"
        for c in ["c0", "c1", "c2", "c3"]:
            x = F.relu(F.conv2d(x, w[f"{p}.{c}.weight"], w[f"{p}.{c}.bias"], stride=2))
        x = torch.sigmoid(ln(w, lin(w, x.flatten(1), p + ".out"), p + ".ln"))
        parts.append(x.reshape(*lead, -1))
    if state is not None:
        x = F.elu(lin(w, state, "encoder.state.0"))
        parts.append(torch.sigmoid(ln(w, lin(w, x, "encoder.state.1"), "encoder.state.ln")))
    return torch.stack(parts).mean(0)


def dynamics(z, a):
    x = mlp(W, torch.cat([z, a], -1), "dynamics")
    return torch.sigmoid(ln(W, x, "dynamics.ln_out"))


def reward(z, a):
    return mlp(W, torch.cat([z, a], -1), "reward")


def qs(w, z, a):
    return [qnet(w, torch.cat([z, a], -1), f"qs.q{k}") for k in range(cfg["num_q"])]


def v(z):
    return qnet(W, z, "v")


def pi(z):
    return torch.tanh(mlp(P, z, "pi"))


H, cams = cfg["horizon"], cfg["cameras"]
gamma, rho, tau = cfg["discount"], cfg["rho"], cfg["expectile"]
obs = [B[f"image{i}"] for i in range(cams)]
nxt = [B[f"next_image{i}"] for i in range(cams)]
state = B.get("state")
next_state = B.get("next_state")
action, rew, mask, done, weights = B["action"], B["reward"], B["mask"], B["done"], B["weights"]

m = [torch.ones_like(done[0])]
for t in range(1, H):
    m.append(m[-1] * (1 - done[t - 1]))

with torch.no_grad():
    z_target = encode(T, nxt, next_state)
    y = rew + gamma * mask * v(encode(W, nxt, next_state))

z = encode(W, obs, state)
cons = rl = qv = vv = prio = 0
latents = []
for t in range(H):
    a = action[t]
    wt = rho ** t * m[t]
    latents.append(z.detach())
    q_all = torch.stack(qs(W, z, a))
    vz = v(z)
    with torch.no_grad():
        i, j = cfg["v_pairs"][t]
        tq = qs(T, z.detach(), a)
        v_target = torch.min(tq[i], tq[j])
    r_hat = reward(z, a)
    z = dynamics(z, a)
    cons = cons + wt * ((z - z_target[t]) ** 2).mean(-1, keepdim=True)
    rl = rl + wt * (r_hat - rew[t]) ** 2
    qv = qv + wt * ((q_all - y[t]) ** 2).sum(0)
    u = v_target - vz
    vv = vv + wt * torch.where(u > 0, tau, 1 - tau) * u ** 2
    prio = prio + (wt * (q_all - y[t]).abs().sum(0)).detach()
total = cfg["consistency_coef"] * cons + cfg["reward_coef"] * rl + cfg["value_coef"] * qv + cfg["value_coef"] * vv
objective = (weights.unsqueeze(-1) * total).mean() / H
objective.backward()

lat = torch.stack(latents)
pl = 0
for t in range(H):
    zt, a = lat[t], action[t]
    with torch.no_grad():
        i, j = cfg["pi_pairs"][t]
        tq = qs(T, zt, a)
        wgt = torch.clamp(torch.exp(cfg["awr_beta"] * (torch.min(tq[i], tq[j]) - v(zt))), max=100.0)
    log_pi = -0.5 * ((pi(zt) - a) ** 2).sum(-1, keepdim=True) - 0.5 * a.shape[-1] * torch.log(torch.tensor(2 * torch.pi))
    pl = pl + rho ** t * (wgt * log_pi).mean()
pl = -pl / H
pl.backward()

# Planner scores G (§3) for fixed sequences, terminal noise and pair, for each λ.
G = {}
with torch.no_grad():
    z0 = encode(W, [B["plan_image0"]], B["plan_state"])
    seqs, eps = B["plan_actions"], B["plan_eps"]
    n = seqs.shape[1]
    for lam in cfg["plan_lambdas"]:
        z = z0.expand(n, -1)
        g = torch.zeros(n, 1)
        for t in range(seqs.shape[0]):
            a = seqs[t]
            step = reward(z, a)
            if lam > 0:
                step = step - lam * torch.stack(qs(W, z, a)).std(0)
            g = g + gamma ** t * step
            z = dynamics(z, a)
        a = torch.clamp(pi(z) + torch.clamp(0.05 * eps, -0.3, 0.3), -1 + 1e-6, 1 - 1e-6)
        q = torch.stack(qs(W, z, a))
        i, j = cfg["plan_pair"]
        term = torch.min(q[i], q[j])
        if lam > 0:
            term = term - lam * q.std(0)
        G[f"plan:{lam}"] = g + gamma ** seqs.shape[0] * term

# TD-MPC's variant (the baseline and the no-in-sample ablation): Q regresses towards
# r + γ·min of two target Qs at (z′, π(z′)) with z′ the online encoding; no V term; the policy
# loss is −Σ_t ρ^t mean min(Q_i, Q_j)(z_t, π(z_t)) through the online Qs.
with torch.no_grad():
    zo = encode(W, nxt, next_state)
    z = encode(W, obs, state)
    qv2 = prio2 = cons2 = rl2 = 0
    for t in range(H):
        a = action[t]
        wt = rho ** t * m[t]
        i, j = cfg["v_pairs"][t]
        tq = qs(T, zo[t], pi(zo[t]))
        y2 = rew[t] + gamma * mask[t] * torch.min(tq[i], tq[j])
        q_all = torch.stack(qs(W, z, a))
        r_hat = reward(z, a)
        z = dynamics(z, a)
        cons2 = cons2 + wt * ((z - z_target[t]) ** 2).mean(-1, keepdim=True)
        rl2 = rl2 + wt * (r_hat - rew[t]) ** 2
        qv2 = qv2 + wt * ((q_all - y2) ** 2).sum(0)
        prio2 = prio2 + wt * (q_all - y2).abs().sum(0)
    total2 = cfg["consistency_coef"] * cons2 + cfg["reward_coef"] * rl2 + cfg["value_coef"] * qv2
    pl2 = 0
    for t in range(H):
        zt = lat[t]
        i, j = cfg["pi_pairs"][t]
        q = qs(W, zt, pi(zt))
        pl2 = pl2 - torch.min(q[i], q[j]).mean() * rho ** t

out = {"tdmpc:q_value": qv2, "tdmpc:total": total2, "tdmpc:priorities": prio2.squeeze(-1).clamp(max=1e4),
       "tdmpc:policy": pl2.reshape(1)}
out.update({"consistency": cons, "reward": rl, "q_value": qv, "v_value": vv, "total": total,
       "objective": objective.reshape(1), "priorities": prio.squeeze(-1).clamp(max=1e4), "policy": pl.reshape(1)})
out.update(G)
for name in cfg["grads"]:
    src = P if name.startswith("pi.") else W
    out["grad:" + name] = src[name].grad
save(sys.argv[2], out)
print("ok")
