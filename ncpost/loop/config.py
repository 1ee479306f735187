"""Where everything is: the profile's paths, overridden by the command line's flags."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

from ncpost.errors import BadInput
from ncpost.profile import Profile, profile_relative


@dataclass(frozen=True)
class ServiceConfig:
    """Where everything is; command-line flags override the profile's paths."""

    profile: Profile
    inbox: Path
    jobs: Path
    state: Path
    master: Path
    port: str | None = None
    log_file: Path | None = None


def folder_or_absent(path: Path, name: str) -> None:
    """A folder made if missing, but never in place of a file: checked before anything is
    made beside it."""
    if path.exists() and not path.is_dir():
        raise BadInput(f"the {name} folder is not a folder", source=path)


def resolve_config(
    profile: Profile,
    *,
    port: str | None = None,
    inbox: Path | None = None,
    jobs: Path | None = None,
    state: Path | None = None,
    master: Path | None = None,
    log_file: Path | None = None,
) -> ServiceConfig:
    """Flags first, then the profile (paths relative to the profile file); all four required."""
    svc = profile.service
    chosen = {
        "inbox": inbox or profile_relative(profile, svc.inbox),
        "jobs": jobs or profile_relative(profile, svc.jobs),
        "state": state or profile_relative(profile, svc.state),
        "master": master or profile_relative(profile, profile.nc.master),
    }
    for name, value in chosen.items():
        if value is None:
            key = "nc.master" if name == "master" else f"service.{name}"
            raise BadInput(f"no {name} given: pass --{name} or set it in the profile",
                           source=profile.source or "<profile>", key=key)
    if not chosen["master"].is_file():
        raise BadInput("master program not found", source=chosen["master"])
    if not chosen["jobs"].is_dir():
        raise BadInput("job folder is not a folder" if chosen["jobs"].exists() else
                       "job folder does not exist (is the machine's share mounted?)",
                       source=chosen["jobs"])
    for name in ("inbox", "state"):
        folder_or_absent(chosen[name], name)
    log = log_file or profile_relative(profile, svc.log_file)
    absolute = {k: v.resolve() for k, v in chosen.items()}
    return ServiceConfig(profile, absolute["inbox"], absolute["jobs"], absolute["state"],
                         absolute["master"], port or profile.gauge.port, log)
