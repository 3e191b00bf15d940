from dashboard.api import hookimpl


@hookimpl
def dashboard_setpu(package):
    raise AssertionError("never called")
