"""python -m dolfinx_pearl [run SCENE|FILE.toml] [--set K=V ...] [--out DIR] [--overwrite] [-v] [PETSc options]
   python -m dolfinx_pearl analyze RUN_DIR [--out FILE]
   python -m dolfinx_pearl run --restart RUN_DIR [--set time.t_end=...] [PETSc options]

Bad input ends in one line on stderr and exit status 2, before anything is written.
Arguments with a single leading dash that this CLI does not know (-snes_monitor,
-ksp_type gmres, ...) are handed to PETSc.
"""
import argparse
import logging
import os
import pathlib
import sys

from . import resume, scenes

DEFAULT_SCENE = "tip-pearling"


class ArgumentError(Exception):
    pass


class _Parser(argparse.ArgumentParser):
    def error(self, message):  # one line, exit 2, no usage dump
        raise ArgumentError(message)


def _parser():
    p = _Parser(prog="python -m dolfinx_pearl",
                description="Phase-field simulation of curvature-driven pearling of membrane tubes.")
    sub = p.add_subparsers(dest="command")
    r = sub.add_parser("run", help="run a scene")
    r.add_argument("scene", nargs="?", default=None, help="scene name or TOML file")
    r.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                   help="override a parameter, e.g. --set model.eps=0.5 (TOML value syntax)")
    r.add_argument("--out", default=None, help="output folder (default results/runs/<scene>)")
    r.add_argument("--overwrite", action="store_true", help="replace the run in a non-empty --out")
    r.add_argument("--restart", default=None, metavar="RUN_DIR",
                   help="continue the run in RUN_DIR from its checkpoint (its own scene.toml)")
    r.add_argument("-v", "--verbose", action="store_true",
                   help="show the form compiler's build log (hidden by default)")
    sub.add_parser("list", help="the shipped scenes")
    s = sub.add_parser("show", help="print the resolved parameters of a scene as TOML")
    s.add_argument("scene")
    s.add_argument("--set", action="append", default=[], metavar="KEY=VALUE")
    a = sub.add_parser("analyze", help="pearl analysis of a finished run from its fields.h5")
    a.add_argument("run_dir", help="a run folder (fields.h5 + fields.xdmf)")
    a.add_argument("--out", default=None, help="analysis JSON (default RUN_DIR/analysis.json); "
                   ".csv and .png are written beside it")
    return p


def _split_petsc(argv):
    """(CLI args, PETSc args): unknown single-dash options and their values go to PETSc.

    A PETSc option's value is the word after it, unless that word could be the scene: while
    ``run`` has no scene yet, a PETSc option followed by a shipped scene's name or a .toml file
    is ambiguous (``run -snes_converged_reason onset``: flag and scene, or option and value?)
    and refused, naming the fix."""
    known_flags = {"--set", "--out", "--overwrite", "--restart", "-h", "--help", "-v", "--verbose"}
    takes_value = {"--set", "--out", "--restart"}
    cli, petsc, i = [], [], 0
    positionals = []
    while i < len(argv):
        a = argv[i]
        if a.startswith("-") and not a.startswith("--") and a not in known_flags and len(a) > 2:
            petsc.append(a)
            if i + 1 < len(argv) and not argv[i + 1].startswith("-"):
                word = argv[i + 1]
                scene_open = not positionals or positionals in (["run"], ["show"])
                if scene_open and _names_a_scene(word):
                    raise ArgumentError(f"PETSc option '{a}' is followed by the scene '{word}': "
                                        f"give the scene first (run {word} {a} ...)")
                petsc.append(word)
                i += 1
        else:
            cli.append(a)
            if a in takes_value and i + 1 < len(argv):
                cli.append(argv[i + 1])
                i += 1
            elif not a.startswith("-"):
                positionals.append(a)
        i += 1
    return cli, petsc


def _names_a_scene(word):
    return word in scenes.available() or word.endswith(".toml") or pathlib.Path(word).is_file()


def _rank():
    """This process's MPI rank from the launcher's environment (MPI is not initialised yet)."""
    for var in ("OMPI_COMM_WORLD_RANK", "PMIX_RANK", "PMI_RANK"):
        if os.environ.get(var, "").isdigit():
            return int(os.environ[var])
    return 0


def _refuse(message, rank, mpi_up=True):
    """One line on rank 0, exit 2.  Before MPI is up the other ranks exit 0, silently: a rank that
    exits non-zero makes the launcher kill the job, and Open MPI 5 did so before rank 0 had
    printed; mpirun's status is still rank 0's 2.  Once MPI is up, MPI_Finalize at exit keeps
    every rank until rank 0 has printed."""
    if mpi_up:  # PETSc >= 3.19 would list the user's options, unused by a run that never began
        from petsc4py import PETSc
        PETSc.Options()["options_left"] = "0"
    if rank == 0:
        print(f"dolfinx_pearl: error: {message}", file=sys.stderr, flush=True)
        return 2
    return 2 if mpi_up else 0


def check_run_args(argv):
    """Everything about a command line that needs no MPI, PETSc or dolfinx: parse it and
    resolve and validate the scene.  Returns (args, params or None, PETSc args); raises
    ArgumentError or scenes.SceneError.  The sweep checks each planned run with it."""
    cli_args, petsc_args = _split_petsc(argv)
    if not cli_args or cli_args[0] not in ("run", "list", "show", "analyze", "-h", "--help"):
        cli_args = ["run"] + cli_args
    args = _parser().parse_args(cli_args)
    params = None
    if args.command == "run" and args.restart:
        if args.scene or args.out or args.overwrite:
            raise ArgumentError("--restart RUN_DIR takes the scene and folder of that run: "
                                "no SCENE, --out or --overwrite")
        params = resume.restart_params(args.restart, args.set)
    elif args.command in ("run", "show"):
        params = scenes.load(args.scene or DEFAULT_SCENE, args.set)
    return args, params, petsc_args


def main(argv=None):
    argv = list(sys.argv[1:] if argv is None else argv)
    rank = _rank()
    # Bad input is refused here, before MPI, PETSc or dolfinx are imported (fast, and nothing
    # is written); only the output folder is checked later, by rank 0 alone.
    try:
        args, params, petsc_args = check_run_args(argv)
    except (ArgumentError, scenes.SceneError) as e:
        return _refuse(e, rank, mpi_up=False)
    if args.command == "list":
        if rank == 0:
            shipped = scenes.available()
            width = max(map(len, shipped))
            for name, desc in shipped.items():
                print(f"{name:{width}s} {desc}")
        return 0
    if args.command == "show":
        if rank == 0:
            print(params.to_toml(), end="")
        return 0
    # The XDMF writer keeps its HDF5 file open for the whole run; without this HDF5 locks it
    # and nobody (h5py, ParaView) can look at a run that is still going.
    os.environ.setdefault("HDF5_USE_FILE_LOCKING", "FALSE")
    import petsc4py
    petsc4py.init([sys.argv[0]] + petsc_args)  # before dolfinx imports PETSc
    from . import petsc_check
    petsc_check.record_command_line()  # the top layer of every solver's options
    from mpi4py import MPI
    comm = MPI.COMM_WORLD
    from . import checkpoint, output, postprocess  # MPI, HDF5: past the door
    if not getattr(args, "verbose", False):
        # ffcx builds each form's C with cffi, whose distutils logger puts the root logger
        # back to INFO and logs every compiler command there: a filter, not a level, holds
        logging.getLogger().addFilter(lambda record: record.levelno >= logging.WARNING)
    try:
        if args.command == "analyze":
            report = postprocess.analyze_collective(comm, args.run_dir, args.out)
            if comm.rank == 0:
                postprocess.print_report(report)
            return 0
        out = pathlib.Path(args.restart or args.out or pathlib.Path("results/runs") / params.scene.name)
        if args.restart:
            checkpoint.check_exists(comm, out)
        else:
            output.check_dir(comm, out, args.overwrite)
        if params.scene.kind == "energetics":  # no mesh: the FEM stack is never loaded
            from . import energetics_run as runner
        else:
            from . import run as runner  # dolfinx, gmsh: only for a FEM run
        summary = runner.run(params, out, overwrite=args.overwrite, comm=comm, restart=bool(args.restart))
    except (ArgumentError, scenes.SceneError, output.OutputError, checkpoint.CheckpointError,
            postprocess.AnalysisError) as e:
        return _refuse(e, comm.rank)
    return 0 if summary["status"] == "completed" else 1
