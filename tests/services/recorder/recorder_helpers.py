"""Synthetic frames and events of a robot's episodes, as a sim and a shooter send them."""

import numpy as np

from shared.messages import EpisodeEvent, Frame, Observation


def frame(episode, step, segment=-1, source="policy", value=None):
    obs = Observation(robot_id="r0", step=step, time=step / 10, episode=episode,
                      cameras={"front": np.full((16, 16, 3), step % 250, np.uint8)},
                      state={"proprio": np.full(9, step, np.float32), "objects": np.zeros(6, np.float32)})
    return Frame(observation=obs, action=np.full(7, step / 100, np.float32), source=source, segment=segment,
                 value=value, stage=1 if segment >= 0 else -1)


def event(episode, event_kind, **data):
    return EpisodeEvent(robot_id="r0", episode=episode, step=0, kind=event_kind, data=data)


def shooting_episode(ep):
    """10 frames: policy 0-3, skill segment 0 (4-6, accepted), policy 7-9."""
    frames = [frame(ep, t, value=0.4 if t == 0 else None) for t in range(4)]
    frames += [frame(ep, t, segment=0, source="pick") for t in range(4, 7)]
    frames += [frame(ep, t) for t in range(7, 10)]
    return frames
