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

#endif /* H2FMU_DENSE_LU_H */
