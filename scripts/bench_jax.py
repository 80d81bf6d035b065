"""The network of crates/dice-train/benches/speed.rs in JAX (CPU, XLA): the paper's
Sec. V-C network on 48x64 frames, p = 3, trained on the loss of Eq. 13 with
Nesterov SGD (lr 1e-4, momentum 0.9), timed the same way: the median of 7 runs
after a warm-up, training at mini-batch 500, inference at batch 1 and 256.
Prints `name value` lines. Run by scripts/bench.sh in a venv it makes."""
import time

import jax
import jax.numpy as jnp
import numpy as np

H, W, P, B = 48, 64, 3, 500


def init(key):
    ks = jax.random.split(key, 4)
    he = lambda k, shape, fan_in: jax.random.normal(k, shape) * np.sqrt(2.0 / fan_in)
    return {
        "c1": he(ks[0], (5, 5, 1, 32), 25), "b1": jnp.zeros(32),
        "c2": he(ks[1], (5, 5, 32, 32), 800), "b2": jnp.zeros(32),
        "h": he(ks[2], (32 * (H // 4) * (W // 4), 256), 32 * (H // 4) * (W // 4)), "bh": jnp.zeros(256),
        "o": he(ks[3], (256, 6), 256) * 0.01, "bo": jnp.zeros(6),
    }


def leaky(x):
    return jnp.where(x > 0, x, 0.01 * x)


def pool(x):
    return jax.lax.reduce_window(x, -jnp.inf, jax.lax.max, (1, 2, 2, 1), (1, 2, 2, 1), "VALID")


def forward(params, x, key=None):
    dn = ("NHWC", "HWIO", "NHWC")
    x = pool(leaky(jax.lax.conv_general_dilated(x, params["c1"], (1, 1), "SAME", dimension_numbers=dn) + params["b1"]))
    x = pool(leaky(jax.lax.conv_general_dilated(x, params["c2"], (1, 1), "SAME", dimension_numbers=dn) + params["b2"]))
    x = leaky(x.reshape(x.shape[0], -1) @ params["h"] + params["bh"])
    if key is not None:
        keep = jax.random.bernoulli(key, 0.5, x.shape)
        x = jnp.where(keep, x / 0.5, 0.0)
    return x @ params["o"] + params["bo"]


def loss(params, x, e, key):
    """Eq. 13: mean of ½(Σd + Σ u_k² exp(−d_k)), u = L⁻¹e by forward substitution."""
    a = forward(params, x, key)
    l10, l20, l21, d = a[:, 0], a[:, 1], a[:, 2], a[:, 3:]
    u0 = e[:, 0]
    u1 = e[:, 1] - l10 * u0
    u2 = e[:, 2] - l20 * u0 - l21 * u1
    u = jnp.stack([u0, u1, u2], 1)
    return jnp.mean(0.5 * (d.sum(1) + (u * u * jnp.exp(-d)).sum(1)))


@jax.jit
def train_step(params, velocity, x, e, key):
    g = jax.grad(loss)(params, x, e, key)
    velocity = jax.tree_util.tree_map(lambda v, g: 0.9 * v + g, velocity, g)
    params = jax.tree_util.tree_map(lambda p, v, g: p - 1e-4 * (g + 0.9 * v), params, velocity, g)
    return params, velocity


infer = jax.jit(forward)


def median_seconds(run):
    run()
    times = []
    for _ in range(7):
        t = time.perf_counter()
        run()
        times.append(time.perf_counter() - t)
    return sorted(times)[3]


def main():
    rng = np.random.default_rng(1)
    params = init(jax.random.PRNGKey(0))
    velocity = jax.tree_util.tree_map(jnp.zeros_like, params)
    x = jnp.asarray(rng.uniform(-1, 1, (B, H, W, 1)), jnp.float32)
    e = jnp.asarray(rng.uniform(-1, 1, (B, P)), jnp.float32)
    state = {"p": params, "v": velocity, "k": jax.random.PRNGKey(1)}

    def step():
        state["k"], sub = jax.random.split(state["k"])
        state["p"], state["v"] = train_step(state["p"], state["v"], x, e, sub)
        jax.block_until_ready(state["p"])

    print(f"train_samples_per_s {B / median_seconds(step):.1f}")
    for b in (1, 256):
        xb = x[:b] if b <= B else x
        reps = 64 if b == 1 else 1

        def run():
            for _ in range(reps):
                infer(state["p"], xb).block_until_ready()

        print(f"infer_batch{b}_frames_per_s {b * reps / median_seconds(run):.1f}")


if __name__ == "__main__":
    main()
