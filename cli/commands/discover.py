"""``bmsdb discover`` and ``bmsdb families``: the phrases that recur across the
archive, found once and kept in the catalogue (issue 15)."""
from __future__ import annotations

from typing import Optional

import typer

from ..main import store_of
from ..output import print_fields, print_json, print_table
from ..progress import progress_bar

families_app = typer.Typer(help="The families of recurring phrases 'bmsdb discover' found.",
                           no_args_is_help=True)


def _archive(ctx):
    from bmsdb.archive import Archive
    return Archive.open(store_of(ctx))


def _member_rows(family: dict) -> list[dict]:
    return [{"#": k, "clip": m["clip"], "start": m["start"], "end": m["end"],
             "start_s": m["start_s"], "end_s": m["end_s"], "relation": m["relation"],
             "tempo": m["tempo"], "distance_deg": m["distance_deg"]}
            for k, m in enumerate(family["members"])]


def register(app: typer.Typer) -> None:
    @app.command()
    def discover(ctx: typer.Context,
                 relations: Optional[str] = typer.Option(
                     None, "--relations", help="Comma-separated relations to look for: plain, "
                     "mirrored, reversed, mirrored-reversed (default: all four)."),
                 tempo: str = typer.Option("0.8-1.25", "--tempo", help="Tempo range LOW-HIGH a "
                                           "copy may be danced at, relative to the phrase."),
                 min_length: float = typer.Option(1.0, "--min-length", help="Shortest phrase, "
                                                  "in seconds."),
                 max_deg: float = typer.Option(15.0, "--max-deg", help="Largest mean distance "
                                               "of a copy to the phrase, as an equivalent "
                                               "joint angle in degrees."),
                 rate: Optional[float] = typer.Option(
                     None, "--rate", help="Rate in Hz windows are matched at: 30 divided by a "
                     "whole number (default 10; 30 is the rate before it was a parameter). "
                     "Lower is faster; members' bounds are set at 30 Hz either way."),
                 workers: int = typer.Option(1, "--workers", help="Run on a Dask LocalCluster "
                                             "of this many worker processes (1: in this process)."),
                 dask: Optional[str] = typer.Option(None, "--dask", metavar="ADDRESS",
                                                    help="Run on this Dask scheduler "
                                                    "(tcp://host:8786) instead."),
                 incremental: bool = typer.Option(False, "--incremental", help="Compare only "
                                                  "clips the last run did not see with the rest, "
                                                  "with the last run's parameters."),
                 json: bool = typer.Option(False, "--json", help="Print the run's figures as JSON.")):
        """Find what recurs in the whole archive: every clip against every clip and
        itself, mirrored and reversed too, at tempos in the range; matches are
        chained into families, stored in the catalogue (replacing the last run's).
        Ingest and rm keep them up to date afterwards."""
        from bmsdb.discovery import DiscoveryParams, discover as run
        # --incremental keeps the parameters the stored matches were found with
        params = None if incremental else \
            DiscoveryParams.from_options(relations, tempo, min_length, max_deg, rate)
        with _archive(ctx) as archive, progress_bar("discovering", json) as progress:
            figures = run(archive, params, incremental=incremental, workers=workers,
                          scheduler=dask, progress=progress)
        print_json(figures) if json else print_fields(list(figures.items()))

    @families_app.command("ls")
    def families_ls(ctx: typer.Context,
                    min_members: int = typer.Option(2, "--min-members", help="Only families "
                                                    "with at least this many members."),
                    relation: Optional[str] = typer.Option(None, "--relation", help="Only "
                                                           "families with a member of this "
                                                           "relation to the first."),
                    clip: Optional[str] = typer.Option(None, "--clip", help="Only families "
                                                       "with a member in this clip."),
                    json: bool = typer.Option(False, "--json", help="Print JSON.")):
        """The families, biggest first: size, phrase length, relations, first member."""
        from bmsdb.discovery import family_list
        with _archive(ctx) as archive:
            found = family_list(archive, min_members, relation, clip)
        if json:
            print_json(found)
            return
        print_table([{"id": f["id"], "members": f["size"], "length_s": f["length_s"],
                      "relations": ",".join(f["relations"]),
                      "first": f"{f['members'][0]['clip']} {f['members'][0]['start_s']}-"
                               f"{f['members'][0]['end_s']} s",
                      "clips": len({m['clip'] for m in f['members']})} for f in found],
                    ["id", "members", "length_s", "relations", "first", "clips"])

    @families_app.command("show")
    def families_show(ctx: typer.Context, family_id: int = typer.Argument(..., help="A family id, as families ls shows it."),
                      json: bool = typer.Option(False, "--json", help="Print JSON.")):
        """One family: each member's clip, frames, seconds, relation to the first
        member, tempo and distance in degrees."""
        from bmsdb.discovery import family
        with _archive(ctx) as archive:
            found = family(archive, family_id)
        if json:
            print_json(found)
            return
        typer.echo(f"family {found['id']}: {found['size']} members, phrase "
                   f"{found['length_s']} s, relations {', '.join(found['relations'])}")
        print_table(_member_rows(found))

    app.add_typer(families_app, name="families")
