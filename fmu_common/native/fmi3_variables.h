/* fmi3_variables.h: how fmi3_cosim.c sees the model's variables as FMI 3.0 variables.
 *
 * The model file's table (fmu_model.h, FMU_MODEL.variables, value reference = index) stays the FMI 2.0 view:
 * one scalar per entry, arrays as runs q1[1] .. q1[n]. The FMI 3.0 view groups each run into one array
 * variable over the same entries of values[], so the model files serve both layers unchanged. The table
 * F3_VARIABLES (generated at build time into fmi3_config.h by harness/packaging/fmi3_fmu.py from the same
 * Port list) gives per FMI 3.0 variable its value reference (a scalar keeps its FMI 2.0 value reference, an
 * array takes the one of its first element; the layer's own variables come after the model's), its FMI 3.0
 * access type and the run of values[] it covers.
 */
#ifndef PIPECOSIM_FMI3_VARIABLES_H
#define PIPECOSIM_FMI3_VARIABLES_H

#include <stddef.h>

typedef enum { F3_FLOAT64, F3_INT32, F3_INT64, F3_UINT64, F3_BOOLEAN, F3_STRING } f3_type;

#define F3_TIME (-1)     /* first: the independent variable, the instance's time */
#define F3_CONSTANT (-2) /* first: a value held by the layer (`constant`), e.g. n_modes of a controller */

typedef struct {
    const char* name; /* FMI 3.0 name: "q1" for the array of q1[1] .. q1[n] */
    unsigned vr;
    f3_type type;     /* FMI 3.0 access type (Enumeration: Int64, a Dimension's size: UInt64) */
    int first;        /* index of its first element in FMU_MODEL.variables, or F3_TIME, F3_CONSTANT */
    size_t count;     /* number of elements, 1 for a scalar */
    int structural;   /* causality structuralParameter: only `constant` is accepted (fixed at build time) */
    double constant;  /* the value of a structural parameter or of an F3_CONSTANT variable */
    const char* accepted; /* a structural parameter's accepted value, for messages */
} f3_variable;

#endif
