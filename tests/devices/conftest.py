import pytest

from experiment.devices.fake_sdk import FakeSdk, build_fake_sdk, compiler


@pytest.fixture(scope="session")
def fake_sdk_path(tmp_path_factory):
    if compiler() is None:
        pytest.skip("no C compiler to build the fake Force Dimension SDK")
    return build_fake_sdk(tmp_path_factory.mktemp("fake_sdk"))


@pytest.fixture
def fake_sdk(fake_sdk_path):
    sdk = FakeSdk(fake_sdk_path)
    sdk.reset()
    yield sdk
    sdk.reset()
