"""Defaults and choices of the linear solvers (quasistatic.reduction), in a module without
imports: the command line names them in its help without loading scipy."""

#: Reduced size above which method="auto" switches from CHOLMOD to AMG-preconditioned CG
#: (pyamg installed), and above which it switches to block-Jacobi CG (without pyamg).  The
#: factor's cost grows as N^1.8 and CHOLMOD's 32-bit build stops near 80 000 grains;
#: multigrid CG takes a number of iterations independent of N.  CPU s of setup + 6 solves
#: (benchmarks/results/solvers.md): on the dense benchmark packings CG-AMG takes
#: 0.33 against CHOLMOD's 0.42 at N = 1000 (5991 unknowns), 1.2 against 3.9 at 4000, 3.8
#: against 43 at 16 000 and 41 at 1e5, where CHOLMOD cannot factorize; near jamming (state
#: D, 10 kPa: fewer contacts, a cheaper factor, a harder CG) CHOLMOD wins, 0.21 against
#: 0.77 at N = 1000 and 1.2 against 2.4 at 4000 (21 332 unknowns).  12 000 (N ≈ 2000)
#: keeps the exact factorization, which also certifies positive definiteness, where it
#: takes well under a second either way, and gives N = 4000 dense packings the 3× faster CG.
AMG_ABOVE = 12_000
JACOBI_ABOVE = 30_000

#: Relative residual of the iterative solves (and of the refinement of the non-symmetric
#: system): B and G then agree with the direct solution to 1.7e-8 or better on every benchmark
#: packing, near jamming included (benchmarks/results/solvers.md), 60× inside the 1e-6 aimed
#: at; at 1e-4 the near-jamming error reaches 8.5e-7.  The error is not purely quadratic in
#: the residual: prestress makes the stress coupling differ from Ξᵀ, a first-order term.
#: (A state with a rolling mechanism, where even two direct factorizations differ by up to
#: 2e-5 in G, is ill-conditioned beyond any tolerance.)
ITERATIVE_TOLERANCE = 1e-6

#: Relative asymmetry below which a reduced matrix is symmetric (:func:`is_symmetric`).
SYMMETRY_RTOL = 1e-14

#: Methods of :func:`reduced_solver`: direct ("cholmod", "splu"), conjugate gradients with
#: the best preconditioner available ("cg": AMG with pyamg, else block Jacobi) or a given one.
METHODS = ("auto", "cholmod", "splu", "cg", "cg-amg", "cg-jacobi")
