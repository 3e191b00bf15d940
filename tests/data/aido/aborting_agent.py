"""An agent whose code fails on the first get_commands: the reference wrapper sends 'aborted'."""

from aido_schemas import Context, EpisodeStart, GetCommands, protocol_agent_DB20_timestamps, wrap_direct


class Broken:
    def init(self, context: Context):
        pass

    def on_received_seed(self, data: int):
        pass

    def on_received_episode_start(self, context: Context, data: EpisodeStart):
        pass

    def on_received_observations(self, context: Context, data):
        pass

    def on_received_get_commands(self, context: Context, data: GetCommands):
        raise RuntimeError("the learner's code has a bug")


if __name__ == "__main__":
    wrap_direct(node=Broken(), protocol=protocol_agent_DB20_timestamps)
