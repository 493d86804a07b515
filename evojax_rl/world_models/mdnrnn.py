"""M, the memory model of World Models: an LSTM whose output is a mixture of Gaussians over the next latent.

Ha & Schmidhuber (2018), "World Models", arXiv:1803.10122, section 2.2 and appendix A.2 (after Graves 2013 and
Ha & Eck 2017): M models ``P(z_{t+1} | a_t, z_t, h_t)``. An LSTM of ``hidden_size`` units (256 for CarRacing,
512 for Doom) reads ``[z_t, a_t]`` (a discrete action one-hot) and a dense layer maps its output ``h_{t+1}`` to,
for every latent dimension independently, a mixture of ``num_mixtures`` (5) univariate Gaussians: logits
``pi``, means ``mu`` and log standard deviations ``log sigma``, each ``[latent_size, num_mixtures]``. The Doom
model also predicts whether the agent dies at the next step (``predict_done``: one logit, trained with the
binary cross-entropy).

Temperature (the VizDoom experiment, section 4): sampling at ``tau`` divides the mixture logits by ``tau`` and
multiplies every ``sigma`` by ``sqrt(tau)``, so ``tau -> 0`` picks the likeliest component's mean and
``tau > 1`` makes the dream more uncertain than the data (the Doom table of the paper: a controller evolved in a
noisier dream transfers better).

Training (:func:`train_mdnrnn`) is teacher-forced: the LSTM reads the recorded ``(z_t, a_t)`` of each episode,
and the loss is the mixture's negative log-likelihood of the recorded ``z_{t+1}`` averaged over the alive steps
and the latent dimensions (plus the done term). Each epoch draws the latents afresh from V's stored
``(mu, log sigma^2)`` of each frame rather than training on the means, so M sees V's uncertainty.
"""

from __future__ import annotations

import math
from typing import Any, Callable, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from evojax_rl import checks
from evojax_rl.world_models.epochs import train_epochs
from evojax_rl.world_models.vae import TrainResult

LOG_SQRT_2PI = 0.5 * math.log(2.0 * math.pi)


class Mixture(NamedTuple):
    """M's prediction for the next step: per latent dimension, a mixture of ``K`` Gaussians; and a done logit."""

    logits: jax.Array      # [..., latent_size, K] unnormalised log mixture weights
    mean: jax.Array        # [..., latent_size, K]
    log_sigma: jax.Array   # [..., latent_size, K]
    done_logit: jax.Array  # [...] logit of done at the next step; 0 (p = 0.5, unused) without predict_done


def mixture_nll(mixture: Mixture, target: jax.Array, temperature: float | jax.Array = 1.0) -> jax.Array:
    """Negative log-likelihood of ``target [..., latent_size]`` under the mixture at ``temperature``, per dimension.

    ``-log sum_k softmax(logits / tau)_k N(target; mean_k, (sigma_k sqrt(tau))^2)``, computed in log space
    (logsumexp), shape ``[..., latent_size]``. At ``tau = 1`` this is the training loss of M (section 2.2)."""
    tau = jnp.asarray(temperature, jnp.float32)
    log_weights = jax.nn.log_softmax(mixture.logits / tau, axis=-1)
    log_sigma = mixture.log_sigma + 0.5 * jnp.log(tau)
    standardized = (target[..., None] - mixture.mean) * jnp.exp(-log_sigma)
    log_density = -0.5 * standardized**2 - log_sigma - LOG_SQRT_2PI
    return -jax.scipy.special.logsumexp(log_weights + log_density, axis=-1)


def sample_mixture(mixture: Mixture, key: jax.Array, temperature: float | jax.Array = 1.0) -> jax.Array:
    """One draw ``[..., latent_size]`` from the mixture at ``temperature`` (section 4): per dimension a
    component from ``softmax(logits / tau)``, then its Gaussian with ``sigma * sqrt(tau)``."""
    tau = jnp.asarray(temperature, jnp.float32)
    component_key, noise_key = jax.random.split(key)
    component = jax.random.categorical(component_key, mixture.logits / tau, axis=-1)
    pick = lambda values: jnp.take_along_axis(values, component[..., None], axis=-1)[..., 0]  # noqa: E731
    noise = jax.random.normal(noise_key, component.shape, jnp.float32)
    return pick(mixture.mean) + jnp.exp(pick(mixture.log_sigma)) * jnp.sqrt(tau) * noise


def _module(hidden_size: int, outputs: int):
    import flax.linen as nn

    class MDNRNN(nn.Module):
        """One step: ``(carry, inputs [in]) -> (carry, raw [outputs])``, carry the LSTM's ``(c, h)``."""

        def setup(self):
            self.cell = nn.LSTMCell(hidden_size)
            self.head = nn.Dense(outputs)

        def __call__(self, carry, inputs):
            carry, hidden = self.cell(carry, inputs)
            return carry, self.head(hidden)

    return MDNRNN()


class MDNRNN(NamedTuple):
    """M as pure functions over its flax variables (``params``).

    Attributes:
      latent_size, action_size, discrete, hidden_size, num_mixtures, predict_done: as built.
      init: ``init(key) -> params``.
      initial_carry: ``initial_carry() -> (c, h)``, zeros ``[hidden_size]`` each: the state at an episode's start.
      step: ``step(params, carry, z [latent], action) -> (carry, Mixture)``; ``action`` an int index (discrete)
        or a float ``[action_size]`` vector. The carry's ``h`` (``carry[1]``) is what the controller reads.
      sample_next: ``sample_next(params, carry, z, action, key, temperature) -> (carry, z_next, done)``: one step
        of the dream; ``done`` a bool drawn with probability ``sigmoid(done_logit)`` (always False without
        ``predict_done``).
      sequence_loss: ``sequence_loss(params, z [B, T+1, L], actions [B, T, ...], dones [B, T], mask [B, T])
        -> (loss, (z_nll, done_bce))``, teacher-forced means over the alive steps.
    """

    latent_size: int
    action_size: int
    discrete: bool
    hidden_size: int
    num_mixtures: int
    predict_done: bool
    init: Callable
    initial_carry: Callable
    step: Callable
    sample_next: Callable
    sequence_loss: Callable


def mdnrnn(latent_size: int, action_size: int, *, discrete: bool = False, hidden_size: int = 256,
           num_mixtures: int = 5, predict_done: bool = False) -> MDNRNN:
    """Builds M (Ha & Schmidhuber 2018, section 2.2, appendix A.2; see the module docstring).

    Args:
      latent_size: size of ``z``, int >= 1 (V's ``latent_size``).
      action_size: continuous: the action vector's length; discrete: the number of actions (the input is the
        one-hot action). int >= 1.
      discrete: whether actions are int indices. Default False.
      hidden_size: LSTM units, int >= 1. Default 256 (CarRacing; the paper's Doom M has 512).
      num_mixtures: Gaussians per latent dimension, int >= 1. Default 5 (the paper's).
      predict_done: add the done logit (the paper's Doom model). Default False.
    """
    latent_size = checks.positive_int(latent_size, "latent_size")
    action_size = checks.positive_int(action_size, "action_size")
    discrete = checks.boolean(discrete, "discrete")
    hidden_size = checks.positive_int(hidden_size, "hidden_size")
    num_mixtures = checks.positive_int(num_mixtures, "num_mixtures")
    predict_done = checks.boolean(predict_done, "predict_done")
    mixture_outputs = latent_size * num_mixtures
    module = _module(hidden_size, 3 * mixture_outputs + int(predict_done))

    def action_input(action):
        if discrete:
            return jax.nn.one_hot(jnp.reshape(action, ()).astype(jnp.int32), action_size, dtype=jnp.float32)
        return jnp.reshape(jnp.asarray(action, jnp.float32), (action_size,))

    def initial_carry():
        zeros = jnp.zeros((hidden_size,), jnp.float32)
        return (zeros, zeros)

    def init(key):
        return module.init(key, initial_carry(), jnp.zeros((latent_size + action_size,), jnp.float32))

    def split(raw) -> Mixture:
        shape = (*raw.shape[:-1], latent_size, num_mixtures)
        logits, mean, log_sigma = (raw[..., i * mixture_outputs:(i + 1) * mixture_outputs].reshape(shape)
                                   for i in range(3))
        done_logit = raw[..., -1] if predict_done else jnp.zeros(raw.shape[:-1], raw.dtype)
        return Mixture(logits, mean, log_sigma, done_logit)

    def step(params, carry, z, action):
        inputs = jnp.concatenate([jnp.asarray(z, jnp.float32), action_input(action)])
        carry, raw = module.apply(params, carry, inputs)
        return carry, split(raw)

    def sample_next(params, carry, z, action, key, temperature=1.0):
        carry, mixture = step(params, carry, z, action)
        z_key, done_key = jax.random.split(key)
        z_next = sample_mixture(mixture, z_key, temperature)
        if predict_done:
            done = jax.random.bernoulli(done_key, jax.nn.sigmoid(mixture.done_logit))
        else:
            done = jnp.zeros((), bool)
        return carry, z_next, done

    def episode_outputs(params, z, actions):
        def body(carry, inputs):
            carry, mixture = step(params, carry, *inputs)
            return carry, mixture
        return jax.lax.scan(body, initial_carry(), (z, actions))[1]

    def sequence_loss(params, z, actions, dones, mask):
        mixture = jax.vmap(episode_outputs, in_axes=(None, 0, 0))(params, z[:, :-1], actions)
        mask = mask.astype(jnp.float32)
        alive = jnp.maximum(jnp.sum(mask), 1.0)
        z_nll = jnp.sum(jnp.mean(mixture_nll(mixture, z[:, 1:]), axis=-1) * mask) / alive
        if not predict_done:
            return z_nll, (z_nll, jnp.zeros((), jnp.float32))
        bce = _binary_cross_entropy(mixture.done_logit, dones.astype(jnp.float32))
        done_bce = jnp.sum(bce * mask) / alive
        return z_nll + done_bce, (z_nll, done_bce)

    return MDNRNN(latent_size, action_size, discrete, hidden_size, num_mixtures, predict_done, jax.jit(init),
                  initial_carry, step, sample_next, sequence_loss)


def _binary_cross_entropy(logit, target):
    # -[y log s(x) + (1 - y) log(1 - s(x))], in the stable form max(x, 0) - x y + log(1 + e^-|x|)
    return jnp.maximum(logit, 0.0) - logit * target + jnp.log1p(jnp.exp(-jnp.abs(logit)))


class Sequences(NamedTuple):
    """Episodes as V's latents, padded to the longest (numpy arrays; what :func:`train_mdnrnn` reads).

    ``mean``, ``log_var``: ``[E, T+1, L]`` V's encoding of every frame (frame ``t`` is the one seen before
    action ``t``; the last the one after the last action); ``actions``: ``[E, T]`` int32 or ``[E, T, A]``
    float32; ``dones``: ``[E, T]`` bool, the episode terminated by action ``t``; ``mask``: ``[E, T]`` bool,
    action ``t`` was taken (padding is False)."""

    mean: np.ndarray
    log_var: np.ndarray
    actions: np.ndarray
    dones: np.ndarray
    mask: np.ndarray


def train_mdnrnn(
    model: MDNRNN,
    sequences: Sequences,
    key: jax.Array,
    *,
    epochs: int,
    batch_size: int = 100,
    learning_rate: float = 1e-3,
    grad_clip: float = 1.0,
    sample_latents: bool = True,
    params: Any = None,
    on_epoch: Callable[[int, dict[str, float]], None] | None = None,
    checkpoint: str | None = None,
    on_batch: Callable[[int, int, int], None] | None = None,
) -> TrainResult:
    """Trains M teacher-forced on episodes with Adam (Ha & Schmidhuber 2018, appendix A.2).

    Args:
      model: an :func:`mdnrnn`.
      sequences: :class:`Sequences` (e.g. from :func:`evojax_rl.world_models.pipeline.encode_episodes`).
      key: PRNG key of the initialisation, the shuffles and the latent draws.
      epochs: passes over the episodes, int >= 1.
      batch_size: episodes per Adam step, int >= 1 (at most E). Default 100.
      learning_rate: Adam's step size, finite > 0. Default 1e-3.
      grad_clip: the gradients' global norm is clipped to this, finite > 0 (LSTMs' exploding gradients).
        Default 1.0.
      sample_latents: draw ``z ~ N(mean, exp(log_var))`` each epoch (default); False trains on the means.
      params: start from these instead of a fresh initialisation.
      on_epoch: called after each epoch with ``(epoch, {"loss", "z_nll", "done_bce"})``, epoch means.
      on_batch: called after each Adam step with ``(epoch, batches done in the epoch, batches per epoch)``.
      checkpoint: a file for a checkpoint after every epoch; where it exists, training continues after its
        last epoch with the same end result (:mod:`evojax_rl.world_models.epochs`). Default None: none.

    Returns:
      :class:`~evojax_rl.world_models.vae.TrainResult` with per-epoch ``loss``, ``z_nll`` (nats per latent
      dimension and step) and ``done_bce``.
    """
    import optax

    if not isinstance(model, MDNRNN):
        raise TypeError(f"model must be a world_models.mdnrnn(...), got {model!r}")
    epochs = checks.positive_int(epochs, "epochs")
    batch_size = checks.positive_int(batch_size, "batch_size")
    learning_rate = checks.number(learning_rate, "learning_rate", low=0.0, include_low=False)
    grad_clip = checks.number(grad_clip, "grad_clip", low=0.0, include_low=False)
    sample_latents = checks.boolean(sample_latents, "sample_latents")
    _check_sequences(model, sequences)
    count = sequences.mean.shape[0]
    batch_size = min(batch_size, count)
    optimizer = optax.chain(optax.clip_by_global_norm(grad_clip), optax.adam(learning_rate))
    init_key, key = jax.random.split(key)
    params = model.init(init_key) if params is None else params
    opt_state = optimizer.init(params)

    @jax.jit
    def update(params, opt_state, mean, log_var, actions, dones, mask, noise_key):
        z = mean + jnp.exp(0.5 * log_var) * jax.random.normal(noise_key, mean.shape) if sample_latents else mean
        (loss, (z_nll, done_bce)), grads = jax.value_and_grad(model.sequence_loss, has_aux=True)(
            params, z, actions, dones, mask)
        updates, opt_state = optimizer.update(grads, opt_state, params)
        return optax.apply_updates(params, updates), opt_state, jnp.stack([loss, z_nll, done_bce])

    params, history = train_epochs(
        update, params, opt_state, count=count, batch_size=batch_size, epochs=epochs, key=key,
        batch_of=lambda rows: tuple(jnp.asarray(array[rows]) for array in sequences),
        names=("loss", "z_nll", "done_bce"), owner="train_mdnrnn", advice="lower learning_rate or grad_clip",
        on_epoch=on_epoch, on_batch=on_batch, checkpoint=checkpoint,
        settings={"learning_rate": learning_rate, "grad_clip": grad_clip, "sample_latents": sample_latents})
    return TrainResult(params, history)


def _check_sequences(model: MDNRNN, sequences) -> None:
    if not isinstance(sequences, Sequences):
        raise TypeError(f"sequences must be world_models.mdnrnn.Sequences, got {type(sequences).__name__}")
    count, frames, latent = sequences.mean.shape
    steps = frames - 1
    if latent != model.latent_size:
        raise ValueError(f"sequences have latents of size {latent}, the model's latent_size is {model.latent_size}")
    action_shape = (count, steps) if model.discrete else (count, steps, model.action_size)
    if sequences.actions.shape != action_shape:
        raise ValueError(f"sequences.actions must have shape {action_shape} for this model "
                         f"({'discrete' if model.discrete else 'continuous'}), got {sequences.actions.shape}")
    for name in ("dones", "mask"):
        if getattr(sequences, name).shape != (count, steps):
            raise ValueError(f"sequences.{name} must have shape {(count, steps)}, got {getattr(sequences, name).shape}")


__all__ = ["MDNRNN", "Mixture", "Sequences", "mdnrnn", "train_mdnrnn", "mixture_nll", "sample_mixture"]
