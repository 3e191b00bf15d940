from dashboard.api import hookimpl
from dashboard.state import state  # a core internal: packages may import dashboard.api only


@hookimpl
def dashboard_setup(package):
    package.log.info("the secret key is %d characters", len(state().secret_key))
