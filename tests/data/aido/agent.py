"""An unmodified-style AIDO lane-following agent, as the templates write them: it runs under the
reference wrapper (zuper-nodes-z6) with the reference protocol (aido-protocols-daffy). It drives
forward with a slight left turn, steering a little by the camera image's size (deterministic).
With FORWARD_AGENT_STRAIGHT=1 in its environment it drives straight ahead: where it goes then
does not depend on which frames it saw (a test of a collision with a robot parked ahead)."""

import os

from aido_schemas import (Context, DB20Commands, DB20ObservationsWithTimestamp, EpisodeStart, GetCommands,
                          LEDSCommands, PWMCommands, RGB, protocol_agent_DB20_timestamps, wrap_direct)


STRAIGHT = os.environ.get("FORWARD_AGENT_STRAIGHT") == "1"  # the wrapper owns argv


class ForwardAgent:
    def init(self, context: Context):
        self.last_size = 0
        self.observations = 0
        context.info("ForwardAgent ready")

    def on_received_seed(self, data: int):
        self.seed = data

    def on_received_episode_start(self, context: Context, data: EpisodeStart):
        context.info(f"episode {data.episode_name}")

    def on_received_observations(self, context: Context, data: DB20ObservationsWithTimestamp):
        self.last_size = len(data.camera.jpg_data)
        self.observations += 1

    def on_received_get_commands(self, context: Context, data: GetCommands):
        turn = 0.0 if STRAIGHT else 0.05 + (self.last_size % 7) / 100.0
        wheels = PWMCommands(motor_left=0.3 - turn, motor_right=0.3 + turn)
        green = RGB(0.0, 1.0, 0.0)
        leds = LEDSCommands(green, green, green, green, green)
        context.write("commands", DB20Commands(wheels, leds))


def main():
    wrap_direct(node=ForwardAgent(), protocol=protocol_agent_DB20_timestamps)


if __name__ == "__main__":
    main()
