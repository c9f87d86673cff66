/* ----------------------------------------------------------------------
   sinterflow: the rest test and parking of independent sintering pairs.
   See fix_sinter_rest.h for what it computes.

   Copyright (C) the sinterflow authors.  Compiled into LIGGGHTS and
   therefore distributed under the GNU General Public License, version 2
   or (at your option) any later version, the licence of LIGGGHTS.  It is
   provided WITHOUT ANY WARRANTY; without even the implied warranty of
   MERCHANTABILITY or FITNESS FOR A PARTICULAR PURPOSE.
------------------------------------------------------------------------- */

#include <cmath>
#include <cstdio>
#include <cstring>
#include "fix_sinter_rest.h"
#include "atom.h"
#include "comm.h"
#include "error.h"
#include "force.h"
#include "group.h"
#include "update.h"

using namespace LAMMPS_NS;

// the exponent of the deck's `^2`, read at run time so that the square is libm's pow(x, 2.0) as in the
// equal-style variable it replaces (a compiler folds a literal pow(x, 2.0) into x * x)
static volatile double square_exponent = 2.0;

FixSinterRest::FixSinterRest(LAMMPS *lmp, int narg, char **arg) :
  Fix(lmp, narg, arg), interval(0.0), active_bit(0), active_inverse(0), moving(0)
{
  if (narg < 6)
    error->all(FLERR, "Illegal fix sinter/rest command: fix ID group sinter/rest GROUP interval N "
                      "(K a b rsum change xa xb) x N");
  if (comm->nprocs != 1)
    error->all(FLERR, "fix sinter/rest runs on one process (a pair deck is serial)");
  const int igroup = group->find(arg[3]);
  if (igroup < 0) error->all(FLERR, "fix sinter/rest: its integrated group does not exist");
  active_bit = group->bitmask[igroup];
  active_inverse = group->inversemask[igroup];
  interval = force->numeric(FLERR, arg[4]);
  const int n = force->inumeric(FLERR, arg[5]);
  if (n < 1 || narg != 6 + 7 * n)
    error->all(FLERR, "fix sinter/rest: N must be at least 1 and seven values must follow for each pair");
  for (int k = 0; k < n; k++) {
    char **v = arg + 6 + 7 * k;
    Pair p;
    p.index = force->inumeric(FLERR, v[0]);
    p.a = force->inumeric(FLERR, v[1]);
    p.b = force->inumeric(FLERR, v[2]);
    p.rsum = force->numeric(FLERR, v[3]);
    p.change = force->numeric(FLERR, v[4]);
    p.xa = force->numeric(FLERR, v[5]);
    p.xb = force->numeric(FLERR, v[6]);
    p.last = 0.0;
    p.done = false;
    pairs.push_back(p);
  }
  moving = n;
  scalar_flag = 1;
  global_freq = 1;
  extscalar = 0;
}

int FixSinterRest::setmask()
{
  return 0;          // setup and post_run are called on every fix
}

void FixSinterRest::measure(const Pair &p, double &overlap, double &approach) const
{
  const int i = atom->map(p.a), j = atom->map(p.b);
  if (i < 0 || j < 0) error->one(FLERR, "fix sinter/rest: an atom of a pair does not exist");
  double **x = atom->x, **v = atom->v;
  const double distance = sqrt(pow(x[j][0] - x[i][0], square_exponent) + pow(x[j][1] - x[i][1], square_exponent)
                               + pow(x[j][2] - x[i][2], square_exponent));
  overlap = p.rsum - distance;
  approach = ((v[j][0] - v[i][0]) * (x[j][0] - x[i][0]) + (v[j][1] - v[i][1]) * (x[j][1] - x[i][1])
              + (v[j][2] - v[i][2]) * (x[j][2] - x[i][2])) / distance;
}

void FixSinterRest::park(int id, double xpark) const
{
  const int i = atom->map(id);
  atom->x[i][0] = xpark;
  for (int d = 0; d < 3; d++) {
    atom->v[i][d] = 0.0;
    if (atom->omega) atom->omega[i][d] = 0.0;
  }
  atom->mask[i] &= active_inverse;
}

void FixSinterRest::setup(int)
{
  double approach;
  for (size_t k = 0; k < pairs.size(); k++)
    if (!pairs[k].done) measure(pairs[k], pairs[k].last, approach);
}

void FixSinterRest::post_run()
{
  if (update->nsteps < 1) return;          // a set-up run of 0 steps moves nothing and tests nothing
  for (size_t k = 0; k < pairs.size(); k++) {
    Pair &p = pairs[k];
    if (p.done) continue;
    double overlap, approach;
    measure(p, overlap, approach);
    const bool still = fabs(overlap - p.last) <= p.change && fabs(approach) * interval <= p.change;
    p.last = overlap;
    if (!still) continue;
    p.done = true;
    moving--;
    if (comm->me == 0) {
      if (screen) fprintf(screen, "sinterflow: at rest from here on: pair %d " BIGINT_FORMAT "\n",
                          p.index, update->ntimestep);
      if (logfile) fprintf(logfile, "sinterflow: at rest from here on: pair %d " BIGINT_FORMAT "\n",
                           p.index, update->ntimestep);
    }
    park(p.a, p.xa);
    park(p.b, p.xb);
  }
}

double FixSinterRest::compute_scalar()
{
  return static_cast<double>(moving);
}
