"""A real app linked to a real simulated robot agent (the realtime tests' common setup)."""

import pytest
from helpers import wait_for


@pytest.fixture
def robot_app(agent, make_app, accounts_for):
    app = make_app(robots=[agent.address], robot_token_file=agent.token_file)
    st = app.extensions["robot_dashboard"]
    st.robots.start()
    link = st.robots.links[0]
    assert link.wait_online(10)
    link.subscribe("camera/front")  # what the drive page's camera view does
    assert wait_for(lambda: link.age("camera/front") is not None and link.wanted("telemetry") is not None)
    app.tokens = accounts_for(app)
    app.link = link
    yield app
    st.robots.stop()
