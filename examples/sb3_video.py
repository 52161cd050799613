"""Record a video of the VecEnv's flocks with stable-baselines3's ``VecVideoRecorder``.

``render_mode="rgb_array"`` gives the VecEnv frames: ``get_images()`` is one picture per
flock and ``render()`` tiles them, which the recorder writes as an mp4 (it needs
``pip install moviepy``).  Any policy can fly; here PPO, untrained, just acts.

    python examples/sb3_video.py           # videos/flock-step-0-to-step-100.mp4
"""

from __future__ import annotations

from stable_baselines3 import PPO
from stable_baselines3.common.vec_env import VecVideoRecorder

import flockenv


def main(folder: str = "videos", length: int = 100, n_flocks: int = 4, n_agents: int = 10) -> str:
    venv = flockenv.make_vec_env("flocking", num_envs=n_flocks, n_agents=n_agents,
                                 render_mode="rgb_array")
    model = PPO("MlpPolicy", venv, seed=0, device="cpu")
    env = VecVideoRecorder(venv, folder, record_video_trigger=lambda step: step == 0,
                           video_length=length, name_prefix="flock")
    obs = env.reset()
    for _ in range(length + 1):
        actions, _ = model.predict(obs, deterministic=True)
        obs, _, _, _ = env.step(actions)
    env.close()
    print(f"saved {env.video_path}")
    return env.video_path


if __name__ == "__main__":
    main()
