/* ----------------------------------------------------------------------
   sinterflow: three-stage polymer sintering normal contact model for
   LIGGGHTS 3.8 (pair_style gran model sintering).

   Copyright (C) the sinterflow authors.

   This file is compiled into LIGGGHTS and therefore becomes part of it:
   it is distributed under the terms of the GNU General Public License,
   version 2 or (at your option) any later version, the licence of
   LIGGGHTS.  It is provided WITHOUT ANY WARRANTY; without even the
   implied warranty of MERCHANTABILITY or FITNESS FOR A PARTICULAR
   PURPOSE.  See the GNU General Public License for more details.

   Physics: sinterflow's sintering-model specification, section 2 (the
   visco-elasto-plastic normal force with cohesion and constant adhesion)
   and section 3 (the rate of plastic overlap in three regimes, in the
   "reference" and in the "consistent" formulation).  SI units throughout.
   Both formulations evaluate k2hat = k1 (1 + dk delta_p) after the
   loading-branch update of delta_p (step 3), in the published
   implementation's order.  The reference formulation advances delta_p by
   explicit Euler (spec 2, step 8); the consistent one by the exact solution over the step of the
   linear relaxation that its rate implies (see rateConsistent), which is
   the Euler step when that relaxation is resolved by dt.

   Parameters (all fix property/global ... peratomtypepair N):
     sinterLoadingStiffness      k1 [N/m]
     sinterUnloadingRatio        k2max / k1 [-]            (> 1)
     sinterCohesionRatio         kc / k1 [-]               (>= 0)
     sinterPlasticityDepth       phi_f [-]                 (> 0)
     sinterDamping               gamma_n [kg/s]            (>= 0)
     sinterAdhesion              f_a per unit length [N/m] (reference)
     sinterSurfaceTension        gamma [N/m]
     sinterCompliance            C0 [1/Pa]
     sinterFluidity              C1 [1/(Pa s)]
     sinterSeparationDistance    delta_c [m]
     sinterFormulation           an index: 0 = reference, 1 = consistent
                                 (any other value is rejected at set-up)
     sinterFluidLimit            an index: 1 = delta_f = k2max/(k2max-k1) phi_f D,
                                 0 = delta_f = phi_f D (the paper's text)
     sinterMassConservation      an index: 0 = fixed radii, 1 = each particle keeps
                                 its volume: the radii grow in the run
                                 (sintering_mass_conservation.h)

   With mass conservation the law's constants (D, R*, Fa, delta_f and the
   rates) stay those of the initial radii R0 = (3 m / (4 pi rho))^(1/3); only
   the geometry grows: atom->radius of both particles and the overlap
   delta = R1 + R2 - d the law acts on.  Mass and density stay constant.

   Temperature programs (optional, sinter_temperature_program.h): the global
   vector sinterTemperatureProgram scales C1 and gamma of a type pair by
   factors tabulated against the simulated time; without it nothing changes.

   Per-contact history: plastic overlap delta_p [m], regime (1, 2, 3),
   visco-elastic normal force f_n [N] (without the constant adhesion).

   Opt-in tangential stiffness (for `tangential history` friction and
   `rolling_friction`, used by powder beds): the setting
   `sinterTangential on` of pair_style gran connects one more property,
     sinterTangentialRatio       kt / k1 [-]               (>= 0)
   and gives the tangential model kt = ratio k1, gammat = sqrt(ratio)
   gamma_n (the normal oscillator's damping ratio), and as the friction
   limit's load |f_n|, the visco-elastic force that carries the adhesive
   pull (f_n = Fa at the adhesive equilibrium, where Fn = f_n - Fa = 0).
   Off (the default) nothing of this is read and kt = gammat = 0.
------------------------------------------------------------------------- */

#ifdef NORMAL_MODEL
NORMAL_MODEL(SINTERING,sintering,13)
#else
#ifndef NORMAL_MODEL_SINTERING_H_
#define NORMAL_MODEL_SINTERING_H_
#include "contact_models.h"
#include "normal_model_base.h"
#include <cmath>
#include <algorithm>
#include <vector>
#include <cstdio>
#include "atom.h"
#include "error.h"
#include "force.h"
#include "update.h"
#include "global_properties.h"
#include "sintering_mass_conservation.h"
#include "modify.h"
#include "sinter_temperature_program.h"

namespace LIGGGHTS {
namespace ContactModels
{
  namespace SinterflowParams
  {
    inline MatrixProperty* loadingStiffness(PropertyRegistry &r, const char *caller, bool sc)
    { return MODEL_PARAMS::createPerTypePairProperty(r, "sinterLoadingStiffness", caller, sc, 0.0, 1.0e300); }
    inline MatrixProperty* unloadingRatio(PropertyRegistry &r, const char *caller, bool sc)
    { return MODEL_PARAMS::createPerTypePairProperty(r, "sinterUnloadingRatio", caller, sc, 1.0, 1.0e300); }
    inline MatrixProperty* cohesionRatio(PropertyRegistry &r, const char *caller, bool sc)
    { return MODEL_PARAMS::createPerTypePairProperty(r, "sinterCohesionRatio", caller, sc, 0.0, 1.0e300); }
    inline MatrixProperty* plasticityDepth(PropertyRegistry &r, const char *caller, bool sc)
    { return MODEL_PARAMS::createPerTypePairProperty(r, "sinterPlasticityDepth", caller, sc, 1.0e-300, 1.0e300); }
    inline MatrixProperty* damping(PropertyRegistry &r, const char *caller, bool sc)
    { return MODEL_PARAMS::createPerTypePairProperty(r, "sinterDamping", caller, sc, 0.0, 1.0e300); }
    inline MatrixProperty* adhesion(PropertyRegistry &r, const char *caller, bool sc)
    { return MODEL_PARAMS::createPerTypePairProperty(r, "sinterAdhesion", caller, sc, 0.0, 1.0e300); }
    inline MatrixProperty* surfaceTension(PropertyRegistry &r, const char *caller, bool sc)
    { return MODEL_PARAMS::createPerTypePairProperty(r, "sinterSurfaceTension", caller, sc, 0.0, 1.0e300); }
    inline MatrixProperty* compliance(PropertyRegistry &r, const char *caller, bool sc)
    { return MODEL_PARAMS::createPerTypePairProperty(r, "sinterCompliance", caller, sc, 0.0, 1.0e300); }
    inline MatrixProperty* fluidity(PropertyRegistry &r, const char *caller, bool sc)
    { return MODEL_PARAMS::createPerTypePairProperty(r, "sinterFluidity", caller, sc, 0.0, 1.0e300); }
    inline MatrixProperty* separationDistance(PropertyRegistry &r, const char *caller, bool sc)
    { return MODEL_PARAMS::createPerTypePairProperty(r, "sinterSeparationDistance", caller, sc, 0.0, 1.0e300); }
    inline MatrixProperty* formulation(PropertyRegistry &r, const char *caller, bool sc)
    { return MODEL_PARAMS::createPerTypePairProperty(r, "sinterFormulation", caller, sc, 0.0, 1.0e300); }
    inline MatrixProperty* fluidLimit(PropertyRegistry &r, const char *caller, bool sc)
    { return MODEL_PARAMS::createPerTypePairProperty(r, "sinterFluidLimit", caller, sc, 0.0, 1.0e300); }
    inline MatrixProperty* massConservation(PropertyRegistry &r, const char *caller, bool sc)
    { return MODEL_PARAMS::createPerTypePairProperty(r, "sinterMassConservation", caller, sc, 0.0, 1.0e300); }
    inline MatrixProperty* tangentialRatio(PropertyRegistry &r, const char *caller, bool sc)
    { return MODEL_PARAMS::createPerTypePairProperty(r, "sinterTangentialRatio", caller, sc, 0.0, 1.0e300); }
  }

  // The formulation index sent by the deck (sinterFormulation); a new formulation takes the next one.
  enum SinterFormulation { SINTER_REFERENCE = 0, SINTER_CONSISTENT = 1, SINTER_FORMULATIONS = 2 };
  enum SinterFluidLimit { SINTER_FLUID_PAPER = 0, SINTER_FLUID_REFERENCE = 1, SINTER_FLUID_LIMITS = 2 };

  template<>
  class NormalModel<SINTERING> : public NormalModelBase
  {
  public:
    NormalModel(LAMMPS * lmp, IContactHistorySetup * hsetup, class ContactModelBase *c) :
      NormalModelBase(lmp, hsetup, c),
      k1(NULL), unloadingRatio(NULL), cohesionRatio(NULL), plasticityDepth(NULL),
      damping(NULL), adhesion(NULL), surfaceTension(NULL), compliance(NULL),
      fluidity(NULL), separationDistance(NULL), formulation(NULL), fluidLimit(NULL),
      massConservation(NULL),
      tangentialStiffness(false), tangentialRatio(NULL)
    {
      history_offset = hsetup->add_history_value("sinterPlasticOverlap", "0");
      hsetup->add_history_value("sinterRegime", "0");
      hsetup->add_history_value("sinterNormalForce", "0");
    }

    inline void registerSettings(Settings & settings)
    { settings.registerOnOff("sinterTangential", tangentialStiffness, false); }
    inline void postSettings(IContactHistorySetup *, ContactModelBase *) {}

    inline void connectToProperties(PropertyRegistry & registry)
    {
      const char *caller = "model sintering";
      registry.registerProperty("sinterLoadingStiffness", &SinterflowParams::loadingStiffness);
      registry.registerProperty("sinterUnloadingRatio", &SinterflowParams::unloadingRatio);
      registry.registerProperty("sinterCohesionRatio", &SinterflowParams::cohesionRatio);
      registry.registerProperty("sinterPlasticityDepth", &SinterflowParams::plasticityDepth);
      registry.registerProperty("sinterDamping", &SinterflowParams::damping);
      registry.registerProperty("sinterAdhesion", &SinterflowParams::adhesion);
      registry.registerProperty("sinterSurfaceTension", &SinterflowParams::surfaceTension);
      registry.registerProperty("sinterCompliance", &SinterflowParams::compliance);
      registry.registerProperty("sinterFluidity", &SinterflowParams::fluidity);
      registry.registerProperty("sinterSeparationDistance", &SinterflowParams::separationDistance);
      registry.registerProperty("sinterFormulation", &SinterflowParams::formulation);
      registry.registerProperty("sinterFluidLimit", &SinterflowParams::fluidLimit);
      registry.registerProperty("sinterMassConservation", &SinterflowParams::massConservation);

      registry.connect("sinterLoadingStiffness", k1, caller);
      registry.connect("sinterUnloadingRatio", unloadingRatio, caller);
      registry.connect("sinterCohesionRatio", cohesionRatio, caller);
      registry.connect("sinterPlasticityDepth", plasticityDepth, caller);
      registry.connect("sinterDamping", damping, caller);
      registry.connect("sinterAdhesion", adhesion, caller);
      registry.connect("sinterSurfaceTension", surfaceTension, caller);
      registry.connect("sinterCompliance", compliance, caller);
      registry.connect("sinterFluidity", fluidity, caller);
      registry.connect("sinterSeparationDistance", separationDistance, caller);
      registry.connect("sinterFormulation", formulation, caller);
      registry.connect("sinterFluidLimit", fluidLimit, caller);
      registry.connect("sinterMassConservation", massConservation, caller);
      if (tangentialStiffness) {
        registry.registerProperty("sinterTangentialRatio", &SinterflowParams::tangentialRatio);
        registry.connect("sinterTangentialRatio", tangentialRatio, caller);
      }

      if (force->cg_active())
        error->cg(FLERR, caller);

      const int ntypes = atom->ntypes;
      memoStride = ntypes + 1;                        // the properties may have changed: forget every Fa
      adhesionMemo.assign(static_cast<size_t>(memoStride) * memoStride, AdhesionMemo());
      referenceMemo.assign(static_cast<size_t>(memoStride) * memoStride, ReferenceMemo());
      for (int i = 1; i <= ntypes; i++)
        for (int j = 1; j <= ntypes; j++) {
          checkIndex("sinterFormulation", formulation[i][j], SINTER_FORMULATIONS, i, j,
                     "0 (reference) or 1 (consistent)");
          checkIndex("sinterFluidLimit", fluidLimit[i][j], SINTER_FLUID_LIMITS, i, j,
                     "0 (phi_f D) or 1 (k2max/(k2max-k1) phi_f D)");
          checkIndex("sinterMassConservation", massConservation[i][j], 2, i, j,
                     "0 (fixed radii) or 1 (each particle keeps its volume)");
        }
      // temperature program: C1(t) and gamma(t) of each type pair (none: isothermal)
      temperatureProgram.connect(modify, error, ntypes, caller);
    }

    inline double stressStrainExponent() { return 1.; }

    inline void surfacesIntersect(SurfacesIntersectData & sidata, ForceData & i_forces, ForceData & j_forces)
    {
      if (sidata.is_wall)
        error->one(FLERR, "model sintering is for particle-particle contacts only");

      const int it = sidata.itype;
      const int jt = sidata.jtype;
      double delta = sidata.deltan;                              // total overlap [m]
      double radi = sidata.radi, radj = sidata.radj;             // the radii of the law's constants [m]
      double vnOverlap = sidata.vn;                              // -d(delta)/dt [m/s]
      if (static_cast<int>(massConservation[it][jt]) == 1
          && !conserveVolumes(sidata, radi, radj, delta, vnOverlap))
        return;                                                  // the doublet came apart
      const double rstar = radi * radj / (radi + radj);
      const double diam = 2.0 * rstar;                            // D = 2 R*

      const double kl = k1[it][jt];
      const double k2max = kl * unloadingRatio[it][jt];
      const double kc = kl * cohesionRatio[it][jt];
      const double phif = plasticityDepth[it][jt];
      const double gamman = damping[it][jt];
      const int form = static_cast<int>(formulation[it][jt]);

      if (sidata.contact_flags) *sidata.contact_flags |= CONTACT_NORMAL_MODEL;
      double * const history = &sidata.contact_history[history_offset];
      double deltap = history[0];

      // spec 2, steps 1-2: fluid limit, slope, unloading stiffness
      const double deltaf = (static_cast<int>(fluidLimit[it][jt]) == SINTER_FLUID_REFERENCE
                             ? k2max / (k2max - kl) : 1.0) * phif * diam;
      const double dk = (k2max / kl - 1.0) / deltaf;

      // step 3: loading branch; k2hat from the updated delta_p (the published order)
      const double d0 = delta / (1.0 + 1.0 / (dk * delta));
      deltap = std::max(deltap, std::min(d0, deltaf));
      const double k2hat = kl * (1.0 + dk * deltap);

      // step 4: elastic force
      double fe = k2hat * (delta - deltap);

      // step 5: cohesion limit
      if (fe < -kc * delta) {
        deltap = (1.0 + kc / k2hat) * delta;
        fe = -kc * delta;
      }

      // step 6: damping (vn > 0 when the particles separate)
      const double fn = fe - gamman * sidata.vn;

      // temperature program: C1 and gamma at the simulated time of this step
      double c1 = fluidity[it][jt];
      double gam = surfaceTension[it][jt];
      if (temperatureProgram.active())
        temperatureProgram.apply(it, jt, update->ntimestep * update->dt, c1, gam);

      // step 7: constant adhesion
      const double fa = adhesionForce(form, it, jt, diam, kl, dk, gam);
      const double Fn = fn - fa;

      // step 8: sintering, explicit Euler once per step after the force
      int regime = 1;
      double rate = 0.0;
      switch (form) {
        case SINTER_CONSISTENT: rate = rateConsistent(it, jt, delta, diam, fn, fa, vnOverlap, k2hat, c1, gam, regime);
                                break;
        default:                rate = rateReference(it, jt, delta, rstar, fn, c1, gam, regime); break;
      }
      deltap += rate * update->dt;
      deltap = std::min(std::max(deltap, 0.0), deltaf);

      if (sidata.computeflag && sidata.shearupdate) {
        history[0] = deltap;
        history[1] = regime;
        history[2] = fn;
      }

      sidata.Fn = Fn;
      sidata.kn = kl;
      sidata.kt = 0.0;
      sidata.gamman = gamman;
      sidata.gammat = 0.0;
      if (tangentialStiffness) {                    // opt-in (header comment); off: the lines above only
        const double ratio = tangentialRatio[it][jt];
        sidata.kt = ratio * kl;
        sidata.gammat = sqrt(ratio) * gamman;
        sidata.Fn = fn;
      }

      i_forces.delta_F[0] += Fn * sidata.en[0];
      i_forces.delta_F[1] += Fn * sidata.en[1];
      i_forces.delta_F[2] += Fn * sidata.en[2];
      j_forces.delta_F[0] -= Fn * sidata.en[0];
      j_forces.delta_F[1] -= Fn * sidata.en[1];
      j_forces.delta_F[2] -= Fn * sidata.en[2];
    }

    inline void surfacesClose(SurfacesCloseData & scdata, ForceData &, ForceData &)
    {
      if (scdata.contact_flags) *scdata.contact_flags &= ~CONTACT_NORMAL_MODEL;
      if (static_cast<int>(massConservation[scdata.itype][scdata.jtype]) == 1) {
        // apart, each particle is the sphere of its own volume again (sintering_mass_conservation.h)
        atom->radius[scdata.i] = SinterflowMass::radiusOfVolume(atom->rmass[scdata.i] / atom->density[scdata.i]);
        atom->radius[scdata.j] = SinterflowMass::radiusOfVolume(atom->rmass[scdata.j] / atom->density[scdata.j]);
      }
      double * const history = &scdata.contact_history[history_offset];
      history[0] = 0.0;
      history[1] = 0.0;
      history[2] = 0.0;
    }

    void beginPass(SurfacesIntersectData&, ForceData&, ForceData&) {}
    void endPass(SurfacesIntersectData&, ForceData&, ForceData&) {}

  private:
    // Mass conservation (sintering_mass_conservation.h): set both particles' radii so that each keeps its
    // volume m/rho at the current centre distance, and the overlap from them; r0i, r0j return the initial
    // radii, which the law's constants keep, and vnOverlap -d(delta)/dt, which the growing radii make
    // (1 - dRi/dd - dRj/dd) times the centres' vn.  False (no force, history cleared, initial radii
    // restored) when the spheres no longer overlap.
    bool conserveVolumes(SurfacesIntersectData & sidata, double &r0i, double &r0j, double &delta,
                         double &vnOverlap)
    {
      const int i = sidata.i, j = sidata.j;
      if (i >= atom->nlocal || j >= atom->nlocal)
        error->one(FLERR, "model sintering: mass conservation needs both particles of a contact on one "
                          "process (run the pair deck serially)");
      const double vi = sidata.mi / atom->density[i];
      const double vj = sidata.mj / atom->density[j];
      r0i = SinterflowMass::radiusOfVolume(vi);
      r0j = SinterflowMass::radiusOfVolume(vj);
      double ri, rj;
      if (!SinterflowMass::conservingRadii(vi, vj, sidata.r, ri, rj)) {
        char buf[320];
        snprintf(buf, sizeof(buf), "model sintering: mass conservation: no two overlapping spheres of the "
                 "volumes of atoms %d and %d lie %g m apart (one would engulf the other); lower "
                 "sinterPlasticityDepth", atom->tag[i], atom->tag[j], sidata.r);
        error->one(FLERR, buf);
      }
      atom->radius[i] = ri;
      atom->radius[j] = rj;
      delta = ri + rj - sidata.r;
      sidata.radi = ri;
      sidata.radj = rj;
      sidata.radsum = ri + rj;
      sidata.deltan = delta;
      if (delta > 0.0) {
        vnOverlap = sidata.vn * (1.0 - SinterflowMass::radiusGrowth(ri, rj, sidata.r));
        return true;
      }
      if (sidata.contact_flags) *sidata.contact_flags &= ~CONTACT_NORMAL_MODEL;
      double * const history = &sidata.contact_history[history_offset];
      history[0] = history[1] = history[2] = 0.0;
      sidata.Fn = 0.0;
      return false;
    }

    // An index property must be a whole number in [0, count): anything else stops the run at set-up.
    void checkIndex(const char *name, double value, int count, int i, int j, const char *meaning) const
    {
      const int index = static_cast<int>(value);
      if (value == static_cast<double>(index) && index >= 0 && index < count) return;
      char buf[320];
      snprintf(buf, sizeof(buf), "model sintering: %s for atom types %d %d is %g; it must be %s", name, i, j,
               value, meaning);
      error->all(FLERR, buf);
    }

    // Constant adhesive force Fa [N].  Reference: f_a * D.  Consistent (spec 3b):
    // the virgin-branch elastic force of spec 2 at delta0 = D (a0/R)^2, so that the
    // adhesive equilibrium is the JKR neck a0/R = (9 pi C0 gamma / D)^(1/3).
    // Fa depends only on the type pair and D (and on gamma under a temperature program), so the last
    // value of each type pair is kept: in a block or bed of equal spheres, and in a batch deck whose
    // pairs have a type each, every contact reuses it and the cbrt is not computed per contact and step.
    struct AdhesionMemo { double diam = 0.0, k1 = 0.0, dk = 0.0, gamma = 0.0, force = 0.0; bool set = false; };

    inline double adhesionForce(int form, int it, int jt, double diam, double kl, double dk, double gam) const
    {
      if (form != SINTER_CONSISTENT)
        return adhesion[it][jt] * diam;
      AdhesionMemo &memo = adhesionMemo[it * memoStride + jt];
      if (memo.set && diam == memo.diam && kl == memo.k1 && dk == memo.dk && gam == memo.gamma)
        return memo.force;
      const double a0 = cbrt(9.0 * M_PI * compliance[it][jt] * gam / diam);
      const double delta0 = diam * a0 * a0;
      const double x = dk * delta0;
      // virgin branch: delta_p = delta x/(1+x), k2hat = k1 (1 + dk delta_p)
      memo.force = kl * delta0 * (1.0 + x + x * x) / ((1.0 + x) * (1.0 + x));
      memo.diam = diam; memo.k1 = kl; memo.dk = dk; memo.gamma = gam; memo.set = true;
      return memo.force;
    }

    // The cube root of x in [1, 2], for the reference rate's 1 + cos(theta) and 2 - cos(theta) (cos in (0, 1]):
    // a quadratic start (within 8e-4 of x^(1/3) on [1, 2]), one Halley step, one Newton step in correction form.
    // Within 0.83 ulp of the exact cube root on [1, 2] (libm's cbrt: 2.6 ulp), in about a third of libm's time,
    // which goes through frexp and ldexp (131 instructions per call; the two calls were 17 % of a reference
    // deck's instructions).  physics/contact.py computes the same operations in the same order: the same bits.
    static inline double cbrtOneToTwo(double x)
    {
      double y = 0.6242545790901809 + x * (0.43554184989996936 - 0.0590105588925602 * x);
      const double y3 = y * y * y;
      y = y * (y3 + 2.0 * x) / (2.0 * y3 + x);
      return y - (y * y * y - x) / (3.0 * y * y);
    }

    // spec 3a: the published implementation's rates (not dimensionally consistent).
    // The thresholds rho0, rhovis and the stage-2 prefactor depend only on the type pair, R* and gamma: they are
    // kept per type pair (the same expressions, so the same bits as computing them per contact and step), and
    // pow(2 - c, 5/3) is computed once per step instead of twice.
    struct ReferenceMemo { double rstar = 0.0, gamma = 0.0, dc = 0.0, c0 = 0.0, rho0 = 0.0, rhovis = 0.0,
                           kpre = 0.0; bool set = false; };

    inline double rateReference(int it, int jt, double delta, double rstar, double fn, double c1, double gam,
                                int &regime) const
    {
      const double dc = separationDistance[it][jt];
      const double c0 = compliance[it][jt];
      const double fhat = adhesion[it][jt];
      const double pi3 = M_PI * M_PI * M_PI;
      ReferenceMemo &memo = referenceMemo[it * memoStride + jt];
      if (!(memo.set && rstar == memo.rstar && gam == memo.gamma && dc == memo.dc && c0 == memo.c0)) {
        memo.rho0 = cbrt(9.0 * M_PI * c0 * gam / rstar);
        memo.rhovis = pow(63.0 * pi3, 0.2) * pow(dc / (4.0 * rstar), 0.4);
        memo.kpre = pow(63.0 * pi3 / 16.0, 2.0 / 7.0) * pow(dc / rstar, 2.0 / 7.0);
        memo.rstar = rstar; memo.gamma = gam; memo.dc = dc; memo.c0 = c0; memo.set = true;
      }
      const double rho = sqrt(2.0 * delta / rstar);
      if (rho < memo.rho0) { regime = 1; return 0.0; }
      if (rho <= memo.rhovis) {
        regime = 2;
        const double K = memo.kpre * pow(c1 * gam / rstar, 2.0 / 7.0);
        const double ts = pow(8.0 * delta / (rstar * K), 3.5);
        return rstar * K * (2.0 / 7.0) * pow(ts, -5.0 / 7.0) * (fn / fhat);
      }
      regime = 3;
      // theta = atan(rho): cos(theta) = 1/sqrt(1 + rho^2), sin(theta) = rho cos(theta), tan(theta) = rho, and the
      // powers k/3 of (1 + c) and (2 - c) from one cube root each: the same values to rounding without atan, sin,
      // cos, tan and four pow per contact and step (they were half of a reference deck's time; physics/contact.py
      // computes the same expressions)
      const double c = 1.0 / sqrt(1.0 + rho * rho);
      const double s = rho * c;
      const double u = cbrtOneToTwo(1.0 + c), v = cbrtOneToTwo(2.0 - c);
      const double k1t = rho / 2.0
                       - (s / 6.0) * ((2.0 * (2.0 - c) + (1.0 + c)) / (1.0 + c)) * (2.0 - c);
      const double p53 = (2.0 - c) * v * v;                        // (2 - c)^(5/3)
      const double p43 = (1.0 + c) * u;                            // (1 + c)^(4/3)
      const double thetadot = (8.0 * c1 * gam / rstar) * pow(2.0, -5.0 / 3.0) * c * s
                            / (k1t * k1t * p53 * p43);
      // (4 / ((1 + c)^2 (2 - c)))^(2/3) = 16^(1/3) / ((1 + c)^(4/3) (2 - c)^(2/3)); (1 + c)^(7/3) = (1 + c)^2 u
      const double g = 2.0 * rstar * (cbrt(16.0) / (p43 * v * v)) * s * c * thetadot
                     - 4.0 * cbrt(2.0) * s * s * s * thetadot * (c - 1.0)
                       / ((1.0 + c) * (1.0 + c) * u * p53);
      return g * 2.0 * rstar * (fn / fhat);
    }

    // spec 3b: the paper's analytic law made exact in the quasi-static limit.  With
    // g = d(delta_an)/dt at the pseudo-time t* of the current overlap, the law
    // d(delta_p)/dt = g fn/Fa relaxes fn at the rate lambda = g k2hat/Fa towards
    // f_ss = Fa (d delta/dt)/g.  While the neck is small lambda dt >> 1 (t* ~ 1e-9 s at a0,
    // dt ~ 1e-5 s) and an explicit Euler step overshoots by orders of magnitude, which makes the
    // curve depend on dt.  The step therefore uses the exact solution of this linear relaxation
    // over dt (overlap rate held constant): Euler's step when lambda dt << 1, and a plastic
    // overlap that follows the overlap when lambda dt >> 1.  Returns the mean rate over the step.
    inline double rateConsistent(int it, int jt, double delta, double diam, double fn, double fa,
                                 double vn, double k2hat, double c1, double gam, int &regime) const
    {
      const double dc = separationDistance[it][jt];
      // Per contact and step, so no pow(): (a0/R)^3 = 9 pi C0 gamma / D, and r2 <= (a0/R)^2
      // is tested as r2^3 <= ((a0/R)^3)^2.
      const double invDiam = 1.0 / diam;               // one division, reused (this runs per contact and step)
      const double a0cube = 9.0 * M_PI * compliance[it][jt] * gam * invDiam;
      const double r2 = delta * invDiam;               // (a/R)^2
      if (r2 * r2 * r2 <= a0cube * a0cube) { regime = 1; return 0.0; }
      const double pi3 = M_PI * M_PI * M_PI;
      // (a1/R)^7 = A t ; (a2/R)^2 = B t ; pseudo-times t1 = r2^3.5/A, t2 = r2/B
      const double dcd = dc * invDiam;
      const double A = (63.0 * pi3 / 16.0) * dcd * dcd * (2.0 * c1 * gam * invDiam);
      const double B = 8.0 * c1 * gam * invDiam;
      const double r5 = r2 * r2 * sqrt(r2);            // (a/R)^5 = r2^2.5
      double g;                                        // d(delta_an)/dt at t* [m/s]
      if (r5 * B <= A) { regime = 2; g = (2.0 / 7.0) * delta * A / (r5 * r2); }   // t1 <= t2: (2/7) delta/t1
      else             { regime = 3; g = diam * B; }
      if (!(g > 0.0)) return 0.0;
      const double dt = update->dt;
      const double overlapRate = -vn;                  // d delta/dt
      const double x = g * k2hat * dt / fa;
      const double steady = fa * overlapRate / g;
      // expm1(-x) is exactly -1 in double precision once x > 37.5: skip the call there
      const double relax = x > 40.0 ? -1.0 : expm1(-x);
      const double increment = overlapRate * dt - (fn - steady) * relax / k2hat;
      return increment / dt;
    }

    mutable std::vector<AdhesionMemo> adhesionMemo; // per type pair (it * memoStride + jt): the last Fa
    mutable std::vector<ReferenceMemo> referenceMemo; // per type pair: the reference rate's constants
    int memoStride = 0;
    SinterTemperatureProgram temperatureProgram;   // C1(t), gamma(t) per type pair; empty: isothermal
    double **k1, **unloadingRatio, **cohesionRatio, **plasticityDepth, **damping, **adhesion;
    double **surfaceTension, **compliance, **fluidity, **separationDistance, **formulation, **fluidLimit;
    double **massConservation;
    bool tangentialStiffness;                       // setting sinterTangential (off by default)
    double **tangentialRatio;                       // kt / k1, read only when sinterTangential is on
    int history_offset;
  };
}
}
#endif // NORMAL_MODEL_SINTERING_H_
#endif
