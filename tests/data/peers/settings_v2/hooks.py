from pydantic import BaseModel, ConfigDict

from dashboard.api import hookimpl


class Settings(BaseModel):
    model_config = ConfigDict(extra="forbid")
    greeting: str = "Hello"


@hookimpl
def dashboard_settings_model(package):
    return Settings


@hookimpl
def dashboard_settings_version(package):
    return 2


@hookimpl
def dashboard_settings_migrate(package, values, from_version):
    values = dict(values)
    if from_version == 1 and "word" in values:
        values["greeting"] = values.pop("word")
    return values
