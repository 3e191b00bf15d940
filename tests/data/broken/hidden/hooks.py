from dashboard.api import hookimpl


@hookimpl
def dashboard_conditions(package):
    return {"hidden.never": lambda: False}
