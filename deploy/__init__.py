"""Run profiles (``profiles/*.toml``) and Zenoh configs (``zenoh/``), installed with the
package as ``irl.deploy`` so that an installed ``irl`` finds them outside the checkout."""

from pathlib import Path

DEPLOY_DIR = Path(__file__).resolve().parent
PROFILE_DIR = DEPLOY_DIR / "profiles"
ZENOH_DIR = DEPLOY_DIR / "zenoh"
