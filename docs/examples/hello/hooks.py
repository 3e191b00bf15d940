"""Hooks of the example package: settings, a REST blueprint, a Socket.IO namespace."""

from pydantic import BaseModel, Field

from dashboard.api import ApiBlueprint, ApiModel, PackageNamespace, hookimpl, require


class Settings(BaseModel):
    greeting: str = Field("Hello", max_length=40, title="Greeting word")
    excited: bool = Field(False, title="Add an exclamation mark")


class Greeting(BaseModel):
    text: str


class NameBody(ApiModel):
    name: str = Field(min_length=1, max_length=40)


def greet(package, name: str) -> str:
    s = package.settings
    return f"{s.greeting}, {name}{'!' if s.excited else '.'}"


class HelloNamespace(PackageNamespace):
    def __init__(self, package):
        super().__init__(f"/{package.id}")
        self.pkg = package

    @require("hello.greet")
    def on_wave(self, data):
        name = data.get("name") if isinstance(data, dict) else None
        if not isinstance(name, str) or not 0 < len(name) <= 40:
            return {"ok": False, "error": {"code": "invalid", "message": "name must be 1-40 characters", "status": 422}}
        return {"ok": True, "text": greet(self.pkg, name)}


@hookimpl
def dashboard_settings_model(package):
    return Settings


@hookimpl
def dashboard_setup(package):
    api = ApiBlueprint("hello", __name__)

    @api.post("/greeting", permission=package.permission("greet"), body=NameBody, response=Greeting,
              summary="Greet someone")
    def make_greeting(body: NameBody):
        return Greeting(text=greet(package, body.name))

    package.add_blueprint(api)
    package.add_namespace(HelloNamespace(package))


@hookimpl
def dashboard_page_context(package, page):
    return {"greeting": package.settings.greeting}
