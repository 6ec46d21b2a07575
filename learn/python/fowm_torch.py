"""The TOLD model of docs/learning-algorithm.md §1 in plain PyTorch, as functions of weight
dicts named like the Rust VarStores (`encoder.image0.c0.weight`, `qs.q3.0.bias`, ...). Written in
this project from that description; the reference test (tests/python/reference_losses.py) and the
benchmark (bench_eager.py) both compute with it. No numpy: the torch venv has none.
"""
import json
import struct

import torch
import torch.nn.functional as F

DTYPES = {"F32": torch.float32, "F64": torch.float64, "I64": torch.int64}


def load(path):
    """The tensors of a safetensors file, by name."""
    raw = open(path, "rb").read()
    n = struct.unpack("<Q", raw[:8])[0]
    header = json.loads(raw[8:8 + n])
    data = raw[8 + n:]
    out = {}
    for k, v in header.items():
        if k == "__metadata__":
            continue
        a, b = v["data_offsets"]
        out[k] = torch.frombuffer(bytearray(data[a:b]), dtype=DTYPES[v["dtype"]]).reshape(v["shape"]).clone()
    return out


def lin(w, x, p):
    return F.linear(x, w[p + ".weight"], w[p + ".bias"])


def ln(w, x, p):
    return F.layer_norm(x, (x.shape[-1],), w[p + ".weight"], w[p + ".bias"])


def mlp(w, x, p):
    x = F.mish(ln(w, lin(w, x, p + ".0"), p + ".ln0"))
    x = F.mish(ln(w, lin(w, x, p + ".1"), p + ".ln1"))
    return lin(w, x, p + ".2")


def qnet(w, x, p):
    x = torch.tanh(ln(w, lin(w, x, p + ".0"), p + ".ln0"))
    return lin(w, F.elu(lin(w, x, p + ".1")), p + ".2")


def encode(w, images, state):
    """The mean of each camera's latent and the state's; images [..., 3, S, S] in 0..255."""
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


def dynamics(w, z, a):
    return torch.sigmoid(ln(w, mlp(w, torch.cat([z, a], -1), "dynamics"), "dynamics.ln_out"))


def reward(w, z, a):
    return mlp(w, torch.cat([z, a], -1), "reward")


def qs(w, z, a, k):
    """The k members' Q(z, a), each [N, 1]."""
    x = torch.cat([z, a], -1)
    return [qnet(w, x, f"qs.q{i}") for i in range(k)]


def v(w, z):
    return qnet(w, z, "v")


def pi(w, z):
    return torch.tanh(mlp(w, z, "pi"))
