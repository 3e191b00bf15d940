"""An AIDO agent (real wrapper) that drives forward for 20 steps and then crashes: its process
exits with an error, as a learner's buggy submission does."""

import os

from aido_schemas import (Context, DB20Commands, EpisodeStart, GetCommands, LEDSCommands, PWMCommands, RGB,
                          protocol_agent_DB20_timestamps, wrap_direct)


class Crashing:
    def init(self, context: Context):
        self.steps = 0

    def on_received_seed(self, data: int):
        pass

    def on_received_episode_start(self, context: Context, data: EpisodeStart):
        pass

    def on_received_observations(self, context: Context, data):
        pass

    def on_received_get_commands(self, context: Context, data: GetCommands):
        self.steps += 1
        if self.steps > 20:
            os._exit(3)  # a hard crash: no goodbye on the pipes
        off = RGB(0.0, 0.0, 0.0)
        context.write("commands", DB20Commands(PWMCommands(motor_left=0.4, motor_right=0.4),
                                               LEDSCommands(off, off, off, off, off)))


if __name__ == "__main__":
    wrap_direct(node=Crashing(), protocol=protocol_agent_DB20_timestamps)
