/*
 * dense_lu.h - LU factorisation with partial pivoting of a dense n x n matrix (column-major).
 *
 * For the plant sizes (tens of states) dense LU costs a few microseconds per factorisation,
 * well below one right-hand-side evaluation with its Newton solves, and has no fill-in logic.
 */
#ifndef H2FMU_DENSE_LU_H
#define H2FMU_DENSE_LU_H

/* Factor A (n x n, column-major, overwritten by L\U) with row pivots piv (n).
   Returns 0, or k+1 if column k has no usable pivot (matrix singular to working precision). */
int lu_factor(int n, double *A, int *piv);

/* Solve A x = b in place (b overwritten by x) with the factors of lu_factor. */
void lu_solve(int n, const double *LU, const int *piv, double *b);

/* The nonzero pattern of the factors that lu_factor left in LU (n x n, column-major), for
   lu_solve_pattern: for column k, the rows of L's nonzeros below the diagonal are
   idx[ptr[k] .. ptr[k+1]-1] and those of U's above it idx[ptr[n+1+k] .. ptr[n+2+k]-1], in
   ascending order. ptr: 2n + 2 ints; idx: at most n (n - 1) ints. Costs one pass over LU. */
void lu_pattern(int n, const double *LU, int *ptr, int *idx);

/* lu_solve with the pattern of lu_pattern: the same operations in the same order on the
   nonzeros only, so the same result for finite data (a structural zero's product, 0 * b_k, is
   skipped; it changes nothing unless b_k is not finite). */
void lu_solve_pattern(int n, const double *LU, const int *piv, const int *ptr, const int *idx,
                      double *b);

#endif /* H2FMU_DENSE_LU_H */
