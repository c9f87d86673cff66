/* ----------------------------------------------------------------------
   sinterflow: the rest test and parking of independent sintering pairs
   (templates/pairs.in.j2, sinterflow/decks/pairs.py) for LIGGGHTS 3.8.

   Copyright (C) the sinterflow authors.  Compiled into LIGGGHTS and
   therefore distributed under the GNU General Public License, version 2
   or (at your option) any later version, the licence of LIGGGHTS.  It is
   provided WITHOUT ANY WARRANTY; without even the implied warranty of
   MERCHANTABILITY or FITNESS FOR A PARTICULAR PURPOSE.

     fix ID all sinter/rest GROUP interval N  K a b rsum change xa xb  ...

   GROUP is the integrated group; interval [s] the time between outputs;
   then N pairs, each with its number K in the deck (from 1), its atom
   ids a and b, its radius sum R1 + R2 [m], the overlap change [m] below
   which it is at rest, and the x [m] of its two atoms once parked.  The deck runs one output at a time (`run n pre
   no post no`); after each run of at least one step, every pair not yet at
   rest is tested as the deck's equal-style variables tested it, with the
   same operations in the same order:

     distance = sqrt((xb-xa)^2 + (yb-ya)^2 + (zb-za)^2)      (^ is pow)
     overlap  = rsum - distance
     approach = ((vxb-vxa)(xb-xa) + (vyb-vya)(yb-ya) + (vzb-vza)(zb-za))
                / distance
     at rest  : |overlap - last| <= change and |approach| interval <= change

   where last is the overlap after the previous output (at set-up: the
   overlap then).  A pair at rest is reported on screen and in the log
   ("sinterflow: at rest from here on: pair K STEP") and parked:
   its atoms moved to x = xa, xb, their velocities and angular velocities
   zeroed, and both taken out of GROUP.  The fix's scalar is the number of
   pairs not yet at rest, for the deck's `if` that ends the run.  The test
   runs after the run's last output (post_run), as the deck's commands did,
   so every dump is the same; it replaces per output and pair four variable
   evaluations, an `if` and, at rest, seven commands, which parsed their
   formulas at every output (a fifth of a PS calibration launch's
   instructions).  One process only (a pair deck runs serially).
------------------------------------------------------------------------- */

#ifdef FIX_CLASS

FixStyle(sinter/rest,FixSinterRest)

#else

#ifndef LMP_FIX_SINTER_REST_H
#define LMP_FIX_SINTER_REST_H

#include <vector>
#include "fix.h"

namespace LAMMPS_NS {

class FixSinterRest : public Fix {
 public:
  FixSinterRest(class LAMMPS *, int, char **);
  int setmask();
  void setup(int);
  void post_run();
  double compute_scalar();

 private:
  struct Pair {
    int index, a, b;
    double rsum, change, xa, xb;
    double last;
    bool done;
  };
  std::vector<Pair> pairs;
  double interval;
  int active_bit, active_inverse;
  int moving;

  void measure(const Pair &p, double &overlap, double &approach) const;
  void park(int id, double x) const;
};

}

#endif
#endif
