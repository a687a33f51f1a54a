"""The agent-agnostic visual encoder: model, pre-training objectives, the shaped reward, progress."""
