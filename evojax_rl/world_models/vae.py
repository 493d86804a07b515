"""V, the vision model of World Models: a convolutional variational autoencoder of 64x64 RGB frames.

Ha & Schmidhuber (2018), "World Models", arXiv:1803.10122, section 2.1 and appendix A.1: every
frame is compressed to a latent vector ``z`` of ``latent_size`` numbers (32 for CarRacing, 64 for Doom) by

- an encoder of four convolutions with 4x4 kernels and stride 2 (32, 64, 128, 256 channels, ReLU; 64 -> 31
  -> 14 -> 6 -> 2 pixels, unpadded), flattened to 2 x 2 x 256 = 1024 numbers, and two dense layers giving
  the mean ``mu`` and the log-variance ``log sigma^2`` of a diagonal Gaussian over ``z``;
- a decoder of a dense layer to 1024 numbers, read as a 1 x 1 x 1024 image, and four transposed convolutions
  with 5, 5, 6, 6 kernels and stride 2 (128, 64, 32 channels with ReLU, then 3 with a sigmoid; 1 -> 5 -> 13
  -> 30 -> 64 pixels).

``width`` multiplies every channel count (the paper's network is ``width=1.0``; the tests use 0.125, a
network of a few thousand parameters that trains in seconds on a CPU).

Training (:func:`train_vae`) minimises the paper's loss: the squared reconstruction error summed over the
pixels plus the KL divergence of the encoder's Gaussian from N(0, I), the KL clipped from below at
``kl_tolerance * latent_size`` nats (the paper's KL tolerance of 0.5 per dimension, "free bits" after Kingma
et al. 2016: below that the KL term's gradient is switched off, so that the encoder is not pressed into
posterior collapse). The batch mean of the KL is clipped, not each frame's. The optimiser is Adam.

Frames are float32 in [0, 1] with shape ``[..., 64, 64, 3]`` (uint8 frames from disk are divided by 255 by
:func:`as_float_frames`).
"""

from __future__ import annotations

from typing import Any, Callable, Iterable, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from evojax_rl import checks
from evojax_rl.world_models.epochs import train_epochs

FRAME_SIZE = 64
FRAME_SHAPE = (FRAME_SIZE, FRAME_SIZE, 3)
FRAME_PIXELS = FRAME_SIZE * FRAME_SIZE * 3
ENCODER_CHANNELS = (32, 64, 128, 256)
ENCODER_KERNEL = 4
DECODER_CHANNELS = (128, 64, 32)
DECODER_KERNELS = (5, 5, 6, 6)


def _channels(base: tuple[int, ...], width: float) -> tuple[int, ...]:
    return tuple(max(1, int(round(count * width))) for count in base)


def _module(latent_size: int, width: float):
    import flax.linen as nn

    encoder_channels = _channels(ENCODER_CHANNELS, width)
    decoder_channels = _channels(DECODER_CHANNELS, width)

    class ConvVAE(nn.Module):
        """The network of appendix A.1 (see the module docstring); frames ``[B, 64, 64, 3]``, latents ``[B, L]``."""

        def setup(self):
            self.encoder = [nn.Conv(count, (ENCODER_KERNEL, ENCODER_KERNEL), strides=(2, 2), padding="VALID")
                            for count in encoder_channels]
            self.mean = nn.Dense(latent_size)
            self.log_var = nn.Dense(latent_size)
            # 2 x 2 pixels of the last encoder layer's channels: the paper's 1024 at width 1.
            self.project = nn.Dense(4 * encoder_channels[-1])
            self.decoder = [nn.ConvTranspose(count, (kernel, kernel), strides=(2, 2), padding="VALID")
                            for count, kernel in zip((*decoder_channels, 3), DECODER_KERNELS)]

        def encode(self, frames):
            x = frames
            for conv in self.encoder:
                x = nn.relu(conv(x))
            x = x.reshape(x.shape[0], -1)
            return self.mean(x), self.log_var(x)

        def decode(self, z):
            x = self.project(z).reshape(z.shape[0], 1, 1, -1)
            for deconv in self.decoder[:-1]:
                x = nn.relu(deconv(x))
            return nn.sigmoid(self.decoder[-1](x))

        def __call__(self, frames, noise):
            mean, log_var = self.encode(frames)
            return self.decode(mean + jnp.exp(0.5 * log_var) * noise), mean, log_var

    return ConvVAE()


class VAE(NamedTuple):
    """V as pure functions over its flax variables (``params``).

    Attributes:
      latent_size, width: the hyperparameters it was built with.
      init: ``init(key) -> params``.
      encode: ``encode(params, frames [..., 64, 64, 3]) -> (mean [..., L], log_var [..., L])``.
      decode: ``decode(params, z [..., L]) -> frames [..., 64, 64, 3]`` in (0, 1).
      sample: ``sample(mean, log_var, key) -> z``, the reparameterised draw ``mean + sigma * N(0, 1)``.
      losses: ``losses(params, frames [B, 64, 64, 3], key) -> (reconstruction, kl)``, batch means in nats and
        squared pixel units (the KL not yet clipped).
    """

    latent_size: int
    width: float
    init: Callable[[jax.Array], Any]
    encode: Callable[[Any, jax.Array], tuple[jax.Array, jax.Array]]
    decode: Callable[[Any, jax.Array], jax.Array]
    sample: Callable[[jax.Array, jax.Array, jax.Array], jax.Array]
    losses: Callable[[Any, jax.Array, jax.Array], tuple[jax.Array, jax.Array]]


def _batched(function, tail_dims: int):
    """``function`` of ``[B, *tail]`` arrays applied to ``[..., *tail]`` (any leading shape, none included)."""
    def apply(params, x):
        lead = x.shape[:x.ndim - tail_dims]
        flat = x.reshape((-1, *x.shape[x.ndim - tail_dims:]))
        out = function(params, flat)
        return jax.tree_util.tree_map(lambda leaf: leaf.reshape((*lead, *leaf.shape[1:])), out)
    return apply


def vae(latent_size: int = 32, width: float = 1.0) -> VAE:
    """Builds V (Ha & Schmidhuber 2018, section 2.1, appendix A.1; see the module docstring).

    Args:
      latent_size: size of ``z``, int >= 1. Default 32 (CarRacing; the paper's Doom model has 64).
      width: channel multiplier, a finite number > 0 (channels round to at least 1). Default 1.0: the paper's
        32-64-128-256 encoder and 128-64-32-3 decoder.
    """
    latent_size = checks.positive_int(latent_size, "latent_size")
    width = checks.number(width, "width", low=0.0, include_low=False, what=" (the VAE's channel multiplier)")
    module = _module(latent_size, width)

    def init(key: jax.Array):
        frames = jnp.zeros((1, *FRAME_SHAPE), jnp.float32)
        return module.init(key, frames, jnp.zeros((1, latent_size), jnp.float32))

    def encode_batch(params, frames):
        return module.apply(params, frames.astype(jnp.float32), method="encode")

    def decode_batch(params, z):
        return module.apply(params, z.astype(jnp.float32), method="decode")

    def sample(mean, log_var, key):
        return mean + jnp.exp(0.5 * log_var) * jax.random.normal(key, mean.shape, mean.dtype)

    def losses(params, frames, key):
        frames = frames.astype(jnp.float32)
        noise = jax.random.normal(key, (frames.shape[0], latent_size), jnp.float32)
        reconstruction, mean, log_var = module.apply(params, frames, noise)
        squared_error = jnp.sum((reconstruction - frames) ** 2, axis=(1, 2, 3))
        # KL(N(mean, sigma^2) || N(0, 1)), summed over the latent dimensions (Kingma & Welling 2014, appendix B).
        kl = -0.5 * jnp.sum(1.0 + log_var - mean**2 - jnp.exp(log_var), axis=1)
        return jnp.mean(squared_error), jnp.mean(kl)

    # init compiled: flax's eager initialisation would compile every convolution of the forward pass on its own
    return VAE(latent_size, width, jax.jit(init), _batched(encode_batch, 3), _batched(decode_batch, 1), sample, losses)


def as_float_frames(frames) -> np.ndarray:
    """Frames as float32 in [0, 1]: uint8 frames (0..255, as stored on disk) divided by 255, floats as they are."""
    frames = np.asarray(frames)
    if frames.dtype == np.uint8:
        return frames.astype(np.float32) / np.float32(255.0)
    return frames.astype(np.float32)


def _frames_array(frames) -> np.ndarray:
    if not isinstance(frames, np.ndarray) and not hasattr(frames, "shape"):
        parts = [np.asarray(part) for part in frames]
        if not parts:
            raise ValueError("frames: the iterable gave no arrays of frames")
        frames = np.concatenate(parts)
    frames = np.asarray(frames)
    if frames.ndim != 4 or frames.shape[1:] != FRAME_SHAPE:
        raise ValueError(f"frames must have shape [N, {FRAME_SIZE}, {FRAME_SIZE}, 3], got {frames.shape}")
    if frames.shape[0] < 1:
        raise ValueError("frames must hold at least one frame")
    return frames


class TrainResult(NamedTuple):
    """What a training loop returns: the final ``params`` and per-epoch histories (lists of floats)."""

    params: Any
    history: dict[str, list[float]]


def train_vae(
    model: VAE,
    frames: np.ndarray | Iterable[np.ndarray],
    key: jax.Array,
    *,
    epochs: int,
    batch_size: int = 100,
    learning_rate: float = 1e-4,
    kl_tolerance: float = 0.5,
    params: Any = None,
    on_epoch: Callable[[int, dict[str, float]], None] | None = None,
    checkpoint: str | None = None,
    on_batch: Callable[[int, int, int], None] | None = None,
) -> TrainResult:
    """Trains V on frames with Adam (Ha & Schmidhuber 2018, appendix A.1; see the module docstring).

    Args:
      model: a :func:`vae`.
      frames: ``[N, 64, 64, 3]`` uint8 (0..255) or float (0..1) frames, or an iterable of such arrays (e.g.
        one per rollout shard), concatenated in memory.
      key: PRNG key of the initialisation, the shuffles and the reparameterisation noise.
      epochs: passes over the frames, int >= 1.
      batch_size: frames per Adam step, int >= 1, at most N (smaller N: one batch of N). Default 100.
      learning_rate: Adam's step size, finite > 0. Default 1e-4.
      kl_tolerance: free bits per latent dimension, >= 0: the batch's KL counts as at least
        ``kl_tolerance * latent_size``. Default 0.5 (the paper's).
      params: start from these instead of a fresh initialisation (continued training).
      on_epoch: called after each epoch with ``(epoch, {"loss", "reconstruction", "kl"})``, epoch means.
      on_batch: called after each Adam step with ``(epoch, batches done in the epoch, batches per epoch)``.
      checkpoint: a file for a checkpoint after every epoch; where it exists, training continues after its
        last epoch with the same end result (:mod:`evojax_rl.world_models.epochs`). Default None: none.

    Returns:
      :class:`TrainResult` with ``history`` keys ``loss``, ``reconstruction``, ``kl`` (one entry per epoch, the
      mean over its batches; ``loss`` is the clipped objective that was minimised).
    """
    import optax

    if not isinstance(model, VAE):
        raise TypeError(f"model must be a world_models.vae(...), got {model!r}")
    epochs = checks.positive_int(epochs, "epochs")
    batch_size = checks.positive_int(batch_size, "batch_size")
    learning_rate = checks.number(learning_rate, "learning_rate", low=0.0, include_low=False)
    kl_tolerance = checks.number(kl_tolerance, "kl_tolerance", low=0.0, what=" (free nats per latent dimension)")
    frames = _frames_array(frames)
    count = frames.shape[0]
    batch_size = min(batch_size, count)
    floor = kl_tolerance * model.latent_size
    optimizer = optax.adam(learning_rate)
    init_key, key = jax.random.split(key)
    params = model.init(init_key) if params is None else params
    opt_state = optimizer.init(params)

    def objective(params, batch, noise_key):
        reconstruction, kl = model.losses(params, batch, noise_key)
        return reconstruction + jnp.maximum(kl, floor), (reconstruction, kl)

    @jax.jit
    def update(params, opt_state, batch, noise_key):
        (loss, (reconstruction, kl)), grads = jax.value_and_grad(objective, has_aux=True)(params, batch, noise_key)
        updates, opt_state = optimizer.update(grads, opt_state, params)
        return optax.apply_updates(params, updates), opt_state, jnp.stack([loss, reconstruction, kl])

    params, history = train_epochs(
        update, params, opt_state, count=count, batch_size=batch_size, epochs=epochs, key=key,
        batch_of=lambda rows: (jnp.asarray(as_float_frames(frames[rows])),),
        names=("loss", "reconstruction", "kl"), owner="train_vae", advice="lower learning_rate", on_epoch=on_epoch,
        on_batch=on_batch, checkpoint=checkpoint,
        settings={"learning_rate": learning_rate, "kl_tolerance": kl_tolerance})
    return TrainResult(params, history)


def encode_frames(model: VAE, params, frames, *, batch_size: int = 256) -> tuple[np.ndarray, np.ndarray]:
    """``(mean, log_var)`` ``[N, latent_size]`` float32 of ``[N, 64, 64, 3]`` frames (uint8 or float), encoded
    ``batch_size`` at a time by one compiled program (the last batch padded)."""
    batch_size = checks.positive_int(batch_size, "batch_size")
    frames = _frames_array(frames)
    encode = jax.jit(model.encode)
    means, log_vars = [], []
    for start in range(0, frames.shape[0], batch_size):
        part = as_float_frames(frames[start:start + batch_size])
        size = part.shape[0]
        if size < batch_size:   # one shape, one compilation
            part = np.concatenate([part, np.zeros((batch_size - size, *FRAME_SHAPE), np.float32)])
        mean, log_var = encode(params, jnp.asarray(part))
        means.append(np.asarray(mean)[:size])
        log_vars.append(np.asarray(log_var)[:size])
    return np.concatenate(means), np.concatenate(log_vars)


__all__ = ["VAE", "vae", "train_vae", "encode_frames", "as_float_frames", "TrainResult", "FRAME_SHAPE",
           "FRAME_SIZE", "FRAME_PIXELS"]
