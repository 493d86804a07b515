"""The World Models agent in a real environment: V, M and C as one recurrent Policy over frames.

Ha & Schmidhuber (2018), "World Models", arXiv:1803.10122, section 2 (V, M and C put together): at each
step V encodes the frame into ``z_t``, C acts on ``[z_t, h_t]``, and M advances its state with ``[z_t, a_t]``
to ``h_{t+1}``. The policy's carry is M's LSTM state, so any task whose observation is a flattened 64x64 RGB
frame (``[64 * 64 * 3]``, floats in [0, 1]) runs the agent through the library's rollouts unchanged: a
compiled, vmapped rollout for a JAX task (:func:`evojax_rl.world_models.pixel_cartpole.pixel_cartpole`), the
host rollout for a Gymnasium one (:func:`evojax_rl.world_models.frames.frame_task`).

Only C's parameters are the policy's (what a solver evolves; the paper's CarRacing controller is evolved in the
real environment this way); V's and M's are fixed, closed over. ``z_t`` is V's mean (deterministic), and the
observation ``[z_t, h_t]`` (``[z_t, h_t, c_t]`` with ``use_cell``) is exactly the dream's, so a controller
evolved in the dream deploys here as it is.
"""

from __future__ import annotations

from typing import Any

import jax
import jax.numpy as jnp

from evojax_rl import checks
from evojax_rl.policies.base import Policy
from evojax_rl.world_models.controller import observation, observation_size
from evojax_rl.world_models.mdnrnn import MDNRNN
from evojax_rl.world_models.vae import FRAME_PIXELS, FRAME_SHAPE, VAE


def agent(vae_model: VAE, vae_params: Any, mdnrnn_model: MDNRNN, mdnrnn_params: Any, controller: Policy, *,
          use_cell: bool = False) -> Policy:
    """V + M + C as a Policy over flattened frames (see the module docstring).

    Args:
      vae_model: V (:func:`~evojax_rl.world_models.vae.vae`).
      vae_params: V's trained parameters.
      mdnrnn_model: M (:func:`~evojax_rl.world_models.mdnrnn.mdnrnn`); its ``latent_size`` must be V's.
      mdnrnn_params: M's trained parameters.
      controller: C (:func:`~evojax_rl.world_models.controller.controller`), built for
        ``(latent_size, hidden_size, action_size)``.
      use_cell: hand C ``[z, h, c]`` instead of ``[z, h]`` (C built with ``use_cell=True``; as the dream's
        ``use_cell``, so that C's parameters run unchanged in both). Default False.

    Returns:
      ``Policy("world_models_agent", ...)``: ``init(key, obs_size, action_size)`` (``obs_size`` must be
      64 * 64 * 3) returns C's parameters; the carry is M's ``(c, h)``.
    """
    if not isinstance(vae_model, VAE):
        raise TypeError(f"vae_model must be a world_models.vae(...), got {vae_model!r}")
    if not isinstance(mdnrnn_model, MDNRNN):
        raise TypeError(f"mdnrnn_model must be a world_models.mdnrnn(...), got {mdnrnn_model!r}")
    if not isinstance(controller, Policy):
        raise TypeError(f"controller must be a Policy (world_models.controller(...)), got {controller!r}")
    if vae_model.latent_size != mdnrnn_model.latent_size:
        raise ValueError(f"V's latent_size {vae_model.latent_size} and M's {mdnrnn_model.latent_size} must agree")
    use_cell = checks.boolean(use_cell, "use_cell")
    inner_obs = observation_size(mdnrnn_model.latent_size, mdnrnn_model.hidden_size,
                                                use_cell=use_cell)
    owner = "world_models agent"

    def init(key: jax.Array, obs_size: int, action_size: int):
        if obs_size != FRAME_PIXELS:
            raise ValueError(f"{owner}: the observation must be a flattened 64x64x3 frame ({FRAME_PIXELS} "
                             f"entries), the task's has {obs_size}")
        if action_size != mdnrnn_model.action_size:
            raise ValueError(f"{owner}: M was built for action_size {mdnrnn_model.action_size}, the task has "
                             f"{action_size}")
        return controller.init(key, inner_obs, action_size)

    def initial_carry(params):
        del params
        return mdnrnn_model.initial_carry()

    def apply(params, obs, carry, key):
        z = vae_model.encode(vae_params, jnp.reshape(obs, FRAME_SHAPE))[0]
        action, _ = controller.apply(params, observation(z, carry, use_cell=use_cell), (), key)
        carry, _ = mdnrnn_model.step(mdnrnn_params, carry, z, action)
        return action, carry

    return Policy("world_models_agent", init, initial_carry, apply, recurrent=True)


__all__ = ["agent"]
