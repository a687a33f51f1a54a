"""ACT's own processors."""

from lerobot.policies.act.processor_act import make_act_pre_post_processors

make_ag2manip_act_pre_post_processors = make_act_pre_post_processors
