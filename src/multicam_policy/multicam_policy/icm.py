"""Intrinsic Curiosity Module (Pathak et al. 2017; SPEC 4).

A feature encoder phi, an inverse model that predicts the 6 x 3 factorised action from
``(phi(s_t), phi(s_{t+1}))`` and a forward model that predicts ``phi(s_{t+1})`` from
``(phi(s_t), a_t)``. The intrinsic reward of a transition is the forward model's surprise,
``r_i = eta / 2 * ||phi_hat(s_{t+1}) - phi(s_{t+1})||^2``; the ICM loss is
``(1 - beta) L_inverse + beta L_forward``.
"""

from __future__ import annotations

from dataclasses import dataclass

import torch
from torch import nn
from torch.nn import functional

from multicam_policy.config import TrainingConfig
from multicam_policy.models import (
    AXES,
    CHOICES,
    ActorCritic,
    ObservationLayout,
    make_encoder,
)

_MODEL_UNITS = 256


@dataclass
class CuriosityTerms:
    """ICM outputs for a batch of transitions."""

    intrinsic_reward: torch.Tensor  # (B,), detached, r_i per transition
    inverse_loss: torch.Tensor  # scalar, cross-entropy summed over axes, mean over batch
    forward_loss: torch.Tensor  # scalar, 1/2 ||phi_hat - phi||^2, mean over batch


class CuriosityModule(nn.Module):
    """Feature encoder + inverse model + forward model."""

    def __init__(self, layout: ObservationLayout, config: TrainingConfig) -> None:
        super().__init__()
        self.eta = config.icm_eta
        self.encoder = make_encoder(layout, config, config.icm_feature_units)
        features = self.encoder.output_units
        self.inverse_model = nn.Sequential(
            nn.Linear(2 * features, _MODEL_UNITS), nn.ELU(), nn.Linear(_MODEL_UNITS, AXES * CHOICES)
        )
        self.forward_model = nn.Sequential(
            nn.Linear(features + AXES * CHOICES, _MODEL_UNITS),
            nn.ELU(),
            nn.Linear(_MODEL_UNITS, features),
        )

    def forward(
        self, main: torch.Tensor, next_main: torch.Tensor, actions: torch.Tensor
    ) -> CuriosityTerms:
        """ICM terms for transitions ``(s_t, a_t, s_{t+1})``; ``actions`` are (B, 6) indices."""
        phi = self.encoder(main)
        next_phi = self.encoder(next_main)
        inverse_logits = self.inverse_model(torch.cat([phi, next_phi], dim=1))
        inverse_loss = (
            functional.cross_entropy(
                inverse_logits.view(-1, CHOICES), actions.reshape(-1), reduction="sum"
            )
            / actions.shape[0]
        )
        one_hot = functional.one_hot(actions, CHOICES).float().view(actions.shape[0], -1)
        predicted = self.forward_model(torch.cat([phi, one_hot], dim=1))
        # The target is detached: the forward loss trains the forward model, while phi is
        # shaped by the inverse loss (which keeps it from collapsing to a constant).
        squared_error = 0.5 * (predicted - next_phi.detach()).pow(2).sum(dim=1)
        return CuriosityTerms(
            intrinsic_reward=self.eta * squared_error.detach(),
            inverse_loss=inverse_loss,
            forward_loss=squared_error.mean(),
        )


class CuriosityAgent(nn.Module):
    """Everything the shared Adam trains: the actor-critic and its ICM."""

    def __init__(self, layout: ObservationLayout, config: TrainingConfig) -> None:
        super().__init__()
        self.layout = layout
        self.policy = ActorCritic(layout, config)
        self.icm = CuriosityModule(layout, config)
