from dashboard.api import ApiBlueprint, hookimpl


@hookimpl
def dashboard_setup(package):
    package.add_blueprint(ApiBlueprint("crashing", __name__))
    raise RuntimeError("setup exploded on purpose")
