import pytest

from sim.world import connect


@pytest.fixture
def client():
    c = connect()
    yield c
    c.disconnect()
