"""Round trip: the writer's dataset read back by LeRobot, batched with action chunks, trained on."""

from __future__ import annotations

from pathlib import Path
from typing import Any, cast

import numpy as np
import pytest
import torch

from pipeline.export._lerobot import open_dataset

from .conftest import item

pytestmark = pytest.mark.filterwarnings("ignore:Cannot enable progress bars")

N_OBS, HORIZON, N_ACT = 2, 8, 4


def _delta_timestamps(fps: float) -> dict[str, list[float]]:
    obs = [i / fps for i in range(1 - N_OBS, 1)]
    return {
        "observation.state": obs,
        "observation.images.front": obs,
        "action": [i / fps for i in range(1 - N_OBS, 1 - N_OBS + HORIZON)],
    }


def test_dataloader_gives_action_chunks(dataset: Path) -> None:
    ds = open_dataset(dataset, delta_timestamps=_delta_timestamps(10.0))
    loader = torch.utils.data.DataLoader(ds, batch_size=6, shuffle=False, num_workers=0)
    batch = next(iter(loader))
    assert batch["action"].shape == (6, HORIZON, 8)
    assert batch["observation.images.front"].shape == (6, N_OBS, 3, 48, 48)
    assert batch["observation.state"].shape == (6, N_OBS, 9)
    # The first frame's history is padded (a copy of frame 0), flagged as such.
    assert bool(batch["observation.state_is_pad"][0, 0]) and not bool(
        batch["observation.state_is_pad"][0, 1]
    )
    # Action chunk of frame t = stored actions t-1 .. t+6: joint targets of the following frames.
    plain = open_dataset(dataset)
    actions = np.stack([item(plain, i)["action"].numpy() for i in range(8)])
    np.testing.assert_allclose(batch["action"][1].numpy(), actions[:HORIZON], atol=1e-6)
    np.testing.assert_allclose(
        batch["action"][1, 1, :7].numpy(), item(plain, 2)["observation.state"].numpy()[:7]
    )


@pytest.mark.slow
def test_diffusion_policy_trains_a_few_steps_on_the_cpu(dataset: Path) -> None:
    from lerobot.configs.types import FeatureType
    from lerobot.policies.diffusion.configuration_diffusion import DiffusionConfig
    from lerobot.policies.diffusion.modeling_diffusion import DiffusionPolicy
    from lerobot.policies.factory import make_pre_post_processors
    from lerobot.utils.feature_utils import dataset_to_policy_features

    torch.manual_seed(0)
    ds = open_dataset(dataset, delta_timestamps=_delta_timestamps(10.0))
    features = dataset_to_policy_features(ds.meta.features)
    cfg = DiffusionConfig(
        n_obs_steps=N_OBS,
        horizon=HORIZON,
        n_action_steps=N_ACT,
        drop_n_last_frames=HORIZON - N_ACT - N_OBS + 1,
        pretrained_backbone_weights=None,
        use_group_norm=True,
        spatial_softmax_num_keypoints=8,
        down_dims=(32, 64),
        diffusion_step_embed_dim=32,
        num_train_timesteps=20,
        num_inference_steps=4,
        device="cpu",
        input_features={k: features[k] for k in ("observation.state", "observation.images.front")},
        output_features={k: f for k, f in features.items() if f.type is FeatureType.ACTION},
    )
    policy = DiffusionPolicy(cfg)
    preprocess, postprocess = make_pre_post_processors(cfg, dataset_stats=cast(Any, ds.meta.stats))
    optimizer = torch.optim.Adam(policy.parameters(), lr=1e-3)
    loader = torch.utils.data.DataLoader(ds, batch_size=4, shuffle=True, num_workers=0)
    before = [p.detach().clone() for p in policy.parameters()]
    losses = []
    policy.train()
    for step, batch in enumerate(loader):
        loss, _ = policy.forward(preprocess(batch))
        optimizer.zero_grad()
        loss.backward()
        optimizer.step()
        losses.append(float(loss.detach()))
        if step == 1:
            break
    assert len(losses) == 2 and all(np.isfinite(losses))
    assert any(not torch.equal(a, b) for a, b in zip(before, policy.parameters(), strict=True))

    policy.eval()
    policy.reset()
    frame = item(open_dataset(dataset), 0)
    obs = {k: frame[k][None] for k in ("observation.state", "observation.images.front")}
    with torch.no_grad():
        action = postprocess(policy.select_action(preprocess(obs)))
    assert action.shape == (1, 8) and torch.isfinite(action).all()
