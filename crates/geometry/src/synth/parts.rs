//! The part families: one params struct per family, drawn from seeded ranges in millimetres,
//! and its mesh built from the primitives of [`super::shapes`].
//!
//! Each family's ranges are associated constants of its params struct, and
//! [`PartFamily::envelope`] gives the bounding-box extents those ranges allow, which the tests
//! check every sampled part against.

use super::shapes::{
    Caps, Hole, V2, X, Y, Z, arc, cuboid, extrude, grid, holed_plate, mirror, place, polygon,
    revolve, revolve_arc, sweep, union,
};
use super::{Span, SynthError};
use crate::cloud::PointCloud;
use crate::cloud::mesh::TriangleMesh;
use rand::Rng;
use serde::{Deserialize, Serialize};
use std::f64::consts::{FRAC_PI_2, PI};
use std::fmt;
use std::str::FromStr;

/// Segments around a full circle for revolved parts.
const SEGMENTS: usize = 48;

/// The procedural part families.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum PartFamily {
    /// Car-body shell section: underframe, side walls with window cut-outs, curved roof.
    CarBody,
    /// H-shaped bogie frame: side beams, tubular transoms, axlebox guides, plates with bolt holes.
    BogieFrame,
    /// Wheelset: two flanged wheels on a standard-gauge axle with journals and brake discs.
    Wheelset,
    /// Automatic coupler head: face with cone and funnel, draft shaft, anchor plate.
    Coupler,
    /// Rolled I/H-beam with root fillets.
    IBeam,
    /// Welded T-joint: base plate, web plate, convex fillet beads along both seams.
    TJoint,
    /// L/angle mounting bracket with bend radius, holes and slots, optional gusset.
    Bracket,
    /// High-speed train nose cone: tapered lofted shell with a windscreen recess.
    NoseCone,
}

impl PartFamily {
    /// Every family, in a fixed order.
    pub const ALL: [PartFamily; 8] = [
        PartFamily::CarBody,
        PartFamily::BogieFrame,
        PartFamily::Wheelset,
        PartFamily::Coupler,
        PartFamily::IBeam,
        PartFamily::TJoint,
        PartFamily::Bracket,
        PartFamily::NoseCone,
    ];

    /// The family's name as used on the command line and in dataset paths.
    pub fn name(self) -> &'static str {
        match self {
            PartFamily::CarBody => "car_body",
            PartFamily::BogieFrame => "bogie_frame",
            PartFamily::Wheelset => "wheelset",
            PartFamily::Coupler => "coupler",
            PartFamily::IBeam => "i_beam",
            PartFamily::TJoint => "t_joint",
            PartFamily::Bracket => "bracket",
            PartFamily::NoseCone => "nose_cone",
        }
    }

    /// The ranges of the bounding-box extents (x, y, z, in mm) that the family's parameter
    /// ranges allow.
    pub fn envelope(self) -> [Span; 3] {
        match self {
            PartFamily::CarBody => CarBodyParams::envelope(),
            PartFamily::BogieFrame => BogieFrameParams::envelope(),
            PartFamily::Wheelset => WheelsetParams::envelope(),
            PartFamily::Coupler => CouplerParams::envelope(),
            PartFamily::IBeam => IBeamParams::envelope(),
            PartFamily::TJoint => TJointParams::envelope(),
            PartFamily::Bracket => BracketParams::envelope(),
            PartFamily::NoseCone => NoseConeParams::envelope(),
        }
    }
}

impl fmt::Display for PartFamily {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.name())
    }
}

impl FromStr for PartFamily {
    type Err = SynthError;

    fn from_str(s: &str) -> Result<Self, Self::Err> {
        PartFamily::ALL
            .into_iter()
            .find(|f| f.name() == s)
            .ok_or_else(|| SynthError::UnknownFamily(s.to_string()))
    }
}

/// What every family's params struct provides.
trait Part: Sized {
    /// Draws the parameters from the family's ranges.
    fn sample<R: Rng + ?Sized>(rng: &mut R) -> Self;
    /// Builds the part's surface mesh (mm, z up).
    fn build(&self) -> TriangleMesh;
    /// Bounding-box extent ranges (x, y, z) the parameter ranges allow.
    fn envelope() -> [Span; 3];
}

/// One part's parameters, tagged by family (this is what `meta.json` records).
#[derive(Debug, Clone, PartialEq, Serialize)]
#[serde(tag = "family", rename_all = "snake_case")]
pub enum PartParams {
    /// See [`CarBodyParams`].
    CarBody(CarBodyParams),
    /// See [`BogieFrameParams`].
    BogieFrame(BogieFrameParams),
    /// See [`WheelsetParams`].
    Wheelset(WheelsetParams),
    /// See [`CouplerParams`].
    Coupler(CouplerParams),
    /// See [`IBeamParams`].
    IBeam(IBeamParams),
    /// See [`TJointParams`].
    TJoint(TJointParams),
    /// See [`BracketParams`].
    Bracket(BracketParams),
    /// See [`NoseConeParams`].
    NoseCone(NoseConeParams),
}

impl PartParams {
    /// Draws a part of `family` from its ranges.
    pub fn sample<R: Rng + ?Sized>(family: PartFamily, rng: &mut R) -> Self {
        match family {
            PartFamily::CarBody => PartParams::CarBody(Part::sample(rng)),
            PartFamily::BogieFrame => PartParams::BogieFrame(Part::sample(rng)),
            PartFamily::Wheelset => PartParams::Wheelset(Part::sample(rng)),
            PartFamily::Coupler => PartParams::Coupler(Part::sample(rng)),
            PartFamily::IBeam => PartParams::IBeam(Part::sample(rng)),
            PartFamily::TJoint => PartParams::TJoint(Part::sample(rng)),
            PartFamily::Bracket => PartParams::Bracket(Part::sample(rng)),
            PartFamily::NoseCone => PartParams::NoseCone(Part::sample(rng)),
        }
    }

    /// The family these parameters belong to.
    pub fn family(&self) -> PartFamily {
        match self {
            PartParams::CarBody(_) => PartFamily::CarBody,
            PartParams::BogieFrame(_) => PartFamily::BogieFrame,
            PartParams::Wheelset(_) => PartFamily::Wheelset,
            PartParams::Coupler(_) => PartFamily::Coupler,
            PartParams::IBeam(_) => PartFamily::IBeam,
            PartParams::TJoint(_) => PartFamily::TJoint,
            PartParams::Bracket(_) => PartFamily::Bracket,
            PartParams::NoseCone(_) => PartFamily::NoseCone,
        }
    }

    /// Builds the part's surface mesh in millimetres.
    pub fn build(&self) -> TriangleMesh {
        match self {
            PartParams::CarBody(p) => p.build(),
            PartParams::BogieFrame(p) => p.build(),
            PartParams::Wheelset(p) => p.build(),
            PartParams::Coupler(p) => p.build(),
            PartParams::IBeam(p) => p.build(),
            PartParams::TJoint(p) => p.build(),
            PartParams::Bracket(p) => p.build(),
            PartParams::NoseCone(p) => p.build(),
        }
    }
}

/// A sampled part: its parameters, mesh and surface cloud.
#[derive(Debug, Clone, PartialEq)]
pub struct SampledPart {
    /// The drawn parameters.
    pub params: PartParams,
    /// The surface mesh (mm).
    pub mesh: TriangleMesh,
    /// `points` samples uniform by area on the mesh (mm).
    pub cloud: PointCloud,
}

/// Draws a part of `family`, builds it and samples `points` points on its surface.
pub fn sample_part<R: Rng + ?Sized>(
    family: PartFamily,
    points: usize,
    rng: &mut R,
) -> Result<SampledPart, SynthError> {
    if points == 0 {
        return Err(SynthError::ZeroPoints);
    }
    let params = PartParams::sample(family, rng);
    let mesh = params.build();
    let cloud = mesh.sample_surface(points, rng);
    cloud.validate()?;
    if cloud.is_empty() {
        return Err(crate::cloud::CloudError::Empty.into());
    }
    Ok(SampledPart {
        params,
        mesh,
        cloud,
    })
}

/// Four holes of radius `r`, `inset` from the corners of a `w × h` plate.
fn corner_holes(w: f64, h: f64, inset: f64, r: f64) -> Vec<Hole> {
    [
        [inset, inset],
        [w - inset, inset],
        [w - inset, h - inset],
        [inset, h - inset],
    ]
    .map(|c| Hole::circle(c, r))
    .to_vec()
}

/// Car-body shell section (a slice of a coach body between two cross-sections).
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct CarBodyParams {
    /// Section length along x.
    pub length: f64,
    /// Body width across y.
    pub width: f64,
    /// Side-wall height above the underframe.
    pub wall_height: f64,
    /// Rise of the roof arc above the wall tops.
    pub roof_rise: f64,
    /// Shell thickness.
    pub shell: f64,
    /// Underframe depth.
    pub underframe: f64,
    /// Windows per side.
    pub windows: usize,
    /// Window width.
    pub window_width: f64,
    /// Window height.
    pub window_height: f64,
    /// Window sill height above the underframe.
    pub sill: f64,
    /// Window corner radius.
    pub window_corner: f64,
}

impl CarBodyParams {
    const LENGTH: Span = Span(3000.0, 6000.0);
    const WIDTH: Span = Span(2800.0, 3000.0);
    const WALL: Span = Span(1900.0, 2300.0);
    const RISE: Span = Span(350.0, 550.0);
    const SHELL: Span = Span(40.0, 70.0);
    const UNDERFRAME: Span = Span(200.0, 350.0);
    const WINDOW_W: Span = Span(700.0, 1200.0);
    const WINDOW_H: Span = Span(600.0, 900.0);
    const SILL: Span = Span(800.0, 1000.0);
    const CORNER: Span = Span(60.0, 150.0);
}

impl Part for CarBodyParams {
    fn sample<R: Rng + ?Sized>(rng: &mut R) -> Self {
        Self {
            length: Self::LENGTH.sample(rng),
            width: Self::WIDTH.sample(rng),
            wall_height: Self::WALL.sample(rng),
            roof_rise: Self::RISE.sample(rng),
            shell: Self::SHELL.sample(rng),
            underframe: Self::UNDERFRAME.sample(rng),
            windows: rng.random_range(2..=4),
            window_width: Self::WINDOW_W.sample(rng),
            window_height: Self::WINDOW_H.sample(rng),
            sill: Self::SILL.sample(rng),
            window_corner: Self::CORNER.sample(rng),
        }
    }

    fn build(&self) -> TriangleMesh {
        let (l, w, t, f) = (self.length, self.width, self.shell, self.underframe);
        let pitch = l / self.windows.max(1) as f64;
        let ww = self.window_width.min(0.7 * pitch);
        let wh = self.window_height.min(self.wall_height - self.sill - 150.0);
        let holes: Vec<Hole> = (0..self.windows)
            .map(|i| Hole {
                center: [(i as f64 + 0.5) * pitch, self.sill + wh / 2.0],
                half: [ww / 2.0, wh / 2.0],
                corner: self.window_corner,
                depth: None,
            })
            .collect();
        let wall = holed_plate(l, self.wall_height, t, &holes, 32);
        // The roof: a circular arc band through both wall tops and the crown.
        let r = self.roof_rise;
        let rho = (w * w / 4.0 + r * r) / (2.0 * r);
        let zc = f + self.wall_height + r - rho;
        let phi = (w / 2.0 / rho).asin();
        let mut band = arc([0.0, zc], rho, FRAC_PI_2 + phi, FRAC_PI_2 - phi, 40);
        band.extend(arc(
            [0.0, zc],
            rho - t,
            FRAC_PI_2 - phi,
            FRAC_PI_2 + phi,
            40,
        ));
        union([
            cuboid([0.0, -w / 2.0, 0.0], [l, w / 2.0, f], Caps::Both),
            place(wall.clone(), [0.0, w / 2.0 - t, f], [X, Z, Y]),
            place(wall, [0.0, -w / 2.0, f], [X, Z, Y]),
            place(extrude(&band, l, Caps::Both), [0.0; 3], [Y, Z, X]),
        ])
    }

    fn envelope() -> [Span; 3] {
        let z = Span(
            Self::UNDERFRAME.0 + Self::WALL.0 + Self::RISE.0,
            Self::UNDERFRAME.1 + Self::WALL.1 + Self::RISE.1,
        );
        [Self::LENGTH, Self::WIDTH, z]
    }
}

/// H-shaped bogie frame for two axles.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct BogieFrameParams {
    /// Axle spacing.
    pub wheelbase: f64,
    /// Side-beam length beyond each axle.
    pub overhang: f64,
    /// Lateral distance between side-beam centres.
    pub beam_spacing: f64,
    /// Side-beam width.
    pub beam_width: f64,
    /// Side-beam depth at the ends (over the axleboxes).
    pub end_depth: f64,
    /// Side-beam depth in the middle (the dropped centre).
    pub mid_depth: f64,
    /// Height of the end sections' underside above the centre's underside.
    pub end_rise: f64,
    /// Transom tube radius.
    pub transom_radius: f64,
    /// Distance of each transom from the frame centre.
    pub transom_offset: f64,
    /// Axlebox guide depth below the beam ends.
    pub guide_depth: f64,
    /// Bolt-hole radius in the mounting plates.
    pub bolt_radius: f64,
    /// Air-spring seat hole radius.
    pub seat_radius: f64,
}

impl BogieFrameParams {
    const WHEELBASE: Span = Span(2200.0, 2800.0);
    const OVERHANG: Span = Span(350.0, 550.0);
    const SPACING: Span = Span(1900.0, 2050.0);
    const BEAM_W: Span = Span(180.0, 260.0);
    const END_D: Span = Span(220.0, 320.0);
    const MID_D: Span = Span(380.0, 520.0);
    const RISE: Span = Span(180.0, 300.0);
    const TRANSOM_R: Span = Span(90.0, 130.0);
    const TRANSOM_OFF: Span = Span(220.0, 380.0);
    const GUIDE: Span = Span(120.0, 180.0);
    const BOLT_R: Span = Span(22.0, 35.0);
    const SEAT_R: Span = Span(70.0, 100.0);
    /// Seat-plate overhang beyond the beam on each side, and thickness.
    const SEAT_OVERHANG: f64 = 60.0;
    const PLATE_T: f64 = 30.0;
    /// Motor/brake mounting plates hanging under the transoms: width (x) and height (z).
    const MOUNT: [f64; 2] = [300.0, 220.0];
}

impl Part for BogieFrameParams {
    fn sample<R: Rng + ?Sized>(rng: &mut R) -> Self {
        Self {
            wheelbase: Self::WHEELBASE.sample(rng),
            overhang: Self::OVERHANG.sample(rng),
            beam_spacing: Self::SPACING.sample(rng),
            beam_width: Self::BEAM_W.sample(rng),
            end_depth: Self::END_D.sample(rng),
            mid_depth: Self::MID_D.sample(rng),
            end_rise: Self::RISE.sample(rng),
            transom_radius: Self::TRANSOM_R.sample(rng),
            transom_offset: Self::TRANSOM_OFF.sample(rng),
            guide_depth: Self::GUIDE.sample(rng),
            bolt_radius: Self::BOLT_R.sample(rng),
            seat_radius: Self::SEAT_R.sample(rng),
        }
    }

    fn build(&self) -> TriangleMesh {
        let l = self.wheelbase + 2.0 * self.overhang;
        let (h, bw, mh, rise) = (l / 2.0, self.beam_width, self.mid_depth, self.end_rise);
        let (xm, xt, top) = (0.16 * l, 0.26 * l, self.end_rise + self.end_depth);
        let profile = [
            [-h, rise],
            [-xt, rise],
            [-xm, 0.0],
            [xm, 0.0],
            [xt, rise],
            [h, rise],
            [h, top],
            [xt, top],
            [xm, mh],
            [-xm, mh],
            [-xt, top],
            [-h, top],
        ];
        let beam = extrude(&profile, bw, Caps::Both);
        let inner = self.beam_spacing / 2.0 - bw / 2.0;
        let (tr, zt) = (self.transom_radius, mh / 2.0);
        let transom = revolve(&[[tr, -inner], [tr, inner]], 32);
        let (sx, sy) = (500.0, bw + 2.0 * Self::SEAT_OVERHANG);
        let mut seat_holes = corner_holes(sx, sy, 50.0, self.bolt_radius);
        seat_holes.push(Hole::circle([sx / 2.0, sy / 2.0], self.seat_radius));
        let seat = holed_plate(sx, sy, Self::PLATE_T, &seat_holes, 32);
        let [mx, mz] = Self::MOUNT;
        let mount = holed_plate(
            mx,
            mz,
            Self::PLATE_T,
            &corner_holes(mx, mz, 55.0, self.bolt_radius),
            24,
        );
        let gx = 0.06 * self.wheelbase;
        let mut parts = Vec::new();
        for side in [-1.0, 1.0] {
            let y0 = side * self.beam_spacing / 2.0 - bw / 2.0;
            parts.push(place(beam.clone(), [0.0, y0, 0.0], [X, Z, Y]));
            parts.push(place(
                seat.clone(),
                [-sx / 2.0, y0 - Self::SEAT_OVERHANG, mh],
                [X, Y, Z],
            ));
            for end in [-1.0, 1.0] {
                let xc = end * self.wheelbase / 2.0;
                parts.push(cuboid(
                    [xc - gx, y0, rise - self.guide_depth],
                    [xc + gx, y0 + bw, rise],
                    Caps::FarOnly,
                ));
            }
            let xt = side * self.transom_offset;
            parts.push(place(transom.clone(), [xt, 0.0, zt], [X, Z, Y]));
            for lat in [-1.0, 1.0] {
                let ym = lat * self.beam_spacing / 4.0 - Self::PLATE_T / 2.0;
                parts.push(place(
                    mount.clone(),
                    [xt - mx / 2.0, ym, zt - tr - mz],
                    [X, Z, Y],
                ));
            }
        }
        union(parts)
    }

    fn envelope() -> [Span; 3] {
        let x = Span(
            Self::WHEELBASE.0 + 2.0 * Self::OVERHANG.0,
            Self::WHEELBASE.1 + 2.0 * Self::OVERHANG.1,
        );
        let o = 2.0 * Self::SEAT_OVERHANG;
        let y = Span(
            Self::SPACING.0 + Self::BEAM_W.0 + o,
            Self::SPACING.1 + Self::BEAM_W.1 + o,
        );
        // Highest: seat plate or beam ends; lowest: the mounting plates under the transoms
        // (the guides end above the dropped centre, which ends above the plates).
        let top = |mid: f64, rise: f64, end: f64| (mid + Self::PLATE_T).max(rise + end);
        let below = |mid: f64, r: f64| Self::MOUNT[1] + r - mid / 2.0;
        let z = Span(
            top(Self::MID_D.0, Self::RISE.0, Self::END_D.0)
                + below(Self::MID_D.1, Self::TRANSOM_R.0),
            top(Self::MID_D.1, Self::RISE.1, Self::END_D.1)
                + below(Self::MID_D.0, Self::TRANSOM_R.1),
        );
        [x, y, z]
    }
}

/// Wheelset: axle with journals, two flanged wheels at standard gauge, brake discs.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct WheelsetParams {
    /// Wheel tread diameter at the tape circle.
    pub wheel_diameter: f64,
    /// Distance between the wheels' inside faces (1360 ± 3 mm for 1435 mm gauge).
    pub back_to_back: f64,
    /// Rim width.
    pub rim_width: f64,
    /// Flange height above the tread.
    pub flange_height: f64,
    /// Flange thickness.
    pub flange_thickness: f64,
    /// Radial depth of the rim.
    pub rim_depth: f64,
    /// Web (wheel disc) thickness.
    pub web_thickness: f64,
    /// Hub radius.
    pub hub_radius: f64,
    /// Hub length along the axle.
    pub hub_length: f64,
    /// Axle body radius.
    pub axle_radius: f64,
    /// Journal radius.
    pub journal_radius: f64,
    /// Journal length.
    pub journal_length: f64,
    /// Axle-mounted brake discs.
    pub brake_discs: usize,
    /// Brake disc radius.
    pub disc_radius: f64,
    /// Brake disc thickness.
    pub disc_thickness: f64,
}

impl WheelsetParams {
    const DIAMETER: Span = Span(840.0, 960.0);
    const BACK_TO_BACK: Span = Span(1357.0, 1363.0);
    const RIM_W: Span = Span(130.0, 140.0);
    const FLANGE_H: Span = Span(26.0, 32.0);
    const FLANGE_T: Span = Span(28.0, 34.0);
    const RIM_D: Span = Span(60.0, 80.0);
    const WEB_T: Span = Span(22.0, 32.0);
    const HUB_R: Span = Span(110.0, 135.0);
    const HUB_L: Span = Span(170.0, 200.0);
    const AXLE_R: Span = Span(80.0, 95.0);
    const JOURNAL_R: Span = Span(60.0, 70.0);
    const JOURNAL_L: Span = Span(190.0, 230.0);
    const DISC_R: Span = Span(300.0, 320.0);
    const DISC_T: Span = Span(80.0, 110.0);
    /// Dust-guard collar length between hub and journal.
    const COLLAR: f64 = 30.0;
    /// Web plane position across the rim, as a share of the rim width from the inside face.
    const WEB_AT: f64 = 0.55;
}

impl Part for WheelsetParams {
    fn sample<R: Rng + ?Sized>(rng: &mut R) -> Self {
        Self {
            wheel_diameter: Self::DIAMETER.sample(rng),
            back_to_back: Self::BACK_TO_BACK.sample(rng),
            rim_width: Self::RIM_W.sample(rng),
            flange_height: Self::FLANGE_H.sample(rng),
            flange_thickness: Self::FLANGE_T.sample(rng),
            rim_depth: Self::RIM_D.sample(rng),
            web_thickness: Self::WEB_T.sample(rng),
            hub_radius: Self::HUB_R.sample(rng),
            hub_length: Self::HUB_L.sample(rng),
            axle_radius: Self::AXLE_R.sample(rng),
            journal_radius: Self::JOURNAL_R.sample(rng),
            journal_length: Self::JOURNAL_L.sample(rng),
            brake_discs: rng.random_range(0..=3),
            disc_radius: Self::DISC_R.sample(rng),
            disc_thickness: Self::DISC_T.sample(rng),
        }
    }

    fn build(&self) -> TriangleMesh {
        let r = self.wheel_diameter / 2.0;
        let (rf, rin, wr, ft) = (
            r + self.flange_height,
            r - self.rim_depth,
            self.rim_width,
            self.flange_thickness,
        );
        let z0 = self.back_to_back / 2.0;
        let zw = z0 + Self::WEB_AT * wr;
        let (zh0, zh1) = (zw - self.hub_length / 2.0, zw + self.hub_length / 2.0);
        let (ra, wt) = (self.axle_radius, self.web_thickness / 2.0);
        let cone = (wr - ft - 12.0) / 20.0;
        let zj = zh1 + Self::COLLAR;
        // Inside hub face, web, rim, flange, coned tread, outside faces, then the axle end.
        let half = [
            [ra, zh0],
            [self.hub_radius, zh0],
            [self.hub_radius, zw - wt],
            [rin, zw - wt],
            [rin, z0],
            [rf - 8.0, z0],
            [rf, z0 + 0.45 * ft],
            [r + 0.3 * self.flange_height, z0 + ft],
            [r, z0 + ft + 12.0],
            [r - cone, z0 + wr - 6.0],
            [r - cone - 6.0, z0 + wr],
            [rin, z0 + wr],
            [rin, zw + wt],
            [self.hub_radius, zw + wt],
            [self.hub_radius, zh1],
            [ra, zh1],
            [ra, zj],
            [self.journal_radius, zj],
            [self.journal_radius, zj + self.journal_length],
            [0.0, zj + self.journal_length],
        ];
        let side = revolve(&half, SEGMENTS);
        let mut parts = vec![
            mirror(side.clone(), 2),
            side,
            revolve(&[[ra, -zh0], [ra, zh0]], SEGMENTS),
        ];
        let n = self.brake_discs;
        let span = zh0 - 120.0;
        for k in 0..n {
            let zc = -span + 2.0 * span * (k as f64 + 0.5) / n as f64;
            let dt = self.disc_thickness / 2.0;
            parts.push(revolve(
                &[
                    [ra, zc - dt],
                    [self.disc_radius, zc - dt],
                    [self.disc_radius, zc + dt],
                    [ra, zc + dt],
                ],
                SEGMENTS,
            ));
        }
        place(union(parts), [0.0; 3], [X, Z, Y])
    }

    fn envelope() -> [Span; 3] {
        let d = Span(
            Self::DIAMETER.0 + 2.0 * Self::FLANGE_H.0,
            Self::DIAMETER.1 + 2.0 * Self::FLANGE_H.1,
        );
        let end = |b2b: f64, rim: f64, hub: f64, journal: f64| {
            2.0 * (b2b / 2.0 + Self::WEB_AT * rim + hub / 2.0 + Self::COLLAR + journal)
        };
        let y = Span(
            end(
                Self::BACK_TO_BACK.0,
                Self::RIM_W.0,
                Self::HUB_L.0,
                Self::JOURNAL_L.0,
            ),
            end(
                Self::BACK_TO_BACK.1,
                Self::RIM_W.1,
                Self::HUB_L.1,
                Self::JOURNAL_L.1,
            ),
        );
        [d, y, d]
    }
}

/// Automatic (Scharfenberg-type) coupler head with its draft shaft.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct CouplerParams {
    /// Side of the square coupler face.
    pub face: f64,
    /// Head depth along x.
    pub head_depth: f64,
    /// Funnel (socket) radius.
    pub funnel_radius: f64,
    /// Funnel depth.
    pub funnel_depth: f64,
    /// Guide cone base radius.
    pub cone_radius: f64,
    /// Guide cone height.
    pub cone_height: f64,
    /// Draft shaft radius.
    pub shaft_radius: f64,
    /// Draft shaft length.
    pub shaft_length: f64,
    /// Side of the square anchor plate.
    pub anchor: f64,
    /// Anchor plate thickness.
    pub anchor_thickness: f64,
    /// Height of the electrical contact box on top (0: none).
    pub contact_box: f64,
}

impl CouplerParams {
    const FACE: Span = Span(300.0, 400.0);
    const HEAD_D: Span = Span(250.0, 350.0);
    const FUNNEL_R: Span = Span(50.0, 70.0);
    const FUNNEL_D: Span = Span(70.0, 110.0);
    const CONE_R: Span = Span(50.0, 70.0);
    const CONE_H: Span = Span(110.0, 160.0);
    const SHAFT_R: Span = Span(60.0, 90.0);
    const SHAFT_L: Span = Span(600.0, 1000.0);
    const ANCHOR: Span = Span(300.0, 420.0);
    const ANCHOR_T: Span = Span(30.0, 50.0);
    const BOX_H: Span = Span(100.0, 160.0);
}

impl Part for CouplerParams {
    fn sample<R: Rng + ?Sized>(rng: &mut R) -> Self {
        let mut p = Self {
            face: Self::FACE.sample(rng),
            head_depth: Self::HEAD_D.sample(rng),
            funnel_radius: Self::FUNNEL_R.sample(rng),
            funnel_depth: Self::FUNNEL_D.sample(rng),
            cone_radius: Self::CONE_R.sample(rng),
            cone_height: Self::CONE_H.sample(rng),
            shaft_radius: Self::SHAFT_R.sample(rng),
            shaft_length: Self::SHAFT_L.sample(rng),
            anchor: Self::ANCHOR.sample(rng),
            anchor_thickness: Self::ANCHOR_T.sample(rng),
            contact_box: Self::BOX_H.sample(rng),
        };
        if rng.random_bool(0.5) {
            p.contact_box = 0.0;
        }
        p
    }

    fn build(&self) -> TriangleMesh {
        let (s, d) = (self.face, self.head_depth);
        let funnel = Hole {
            center: [0.3 * s, 0.5 * s],
            half: [self.funnel_radius; 2],
            corner: self.funnel_radius,
            depth: Some(self.funnel_depth),
        };
        let head = holed_plate(s, s, d, &[funnel], SEGMENTS);
        let (cr, ch) = (self.cone_radius, self.cone_height);
        let cone = revolve(&[[cr, 0.0], [0.3 * cr, ch], [0.0, ch]], SEGMENTS);
        let shaft = revolve(
            &[
                [self.shaft_radius, 0.0],
                [self.shaft_radius, self.shaft_length],
            ],
            SEGMENTS,
        );
        let (a, at) = (self.anchor, self.anchor_thickness);
        let anchor = holed_plate(a, a, at, &corner_holes(a, a, 0.15 * a, 0.05 * a), 24);
        let back = -d - self.shaft_length;
        let mut parts = vec![
            place(head, [-d, -s / 2.0, -s / 2.0], [Y, Z, X]),
            place(cone, [0.0, 0.2 * s, 0.0], [Y, Z, X]),
            place(shaft, [-d, 0.0, 0.0], [Y, Z, [-1.0, 0.0, 0.0]]),
            place(anchor, [back - at, -a / 2.0, -a / 2.0], [Y, Z, X]),
        ];
        if self.contact_box > 0.0 {
            parts.push(cuboid(
                [-0.9 * d, -0.35 * s, s / 2.0],
                [-0.05 * d, 0.35 * s, s / 2.0 + self.contact_box],
                Caps::NearOnly,
            ));
        }
        union(parts)
    }

    fn envelope() -> [Span; 3] {
        let x = Span(
            Self::CONE_H.0 + Self::HEAD_D.0 + Self::SHAFT_L.0 + Self::ANCHOR_T.0,
            Self::CONE_H.1 + Self::HEAD_D.1 + Self::SHAFT_L.1 + Self::ANCHOR_T.1,
        );
        let y = Span(
            Self::FACE.0.max(Self::ANCHOR.0),
            Self::FACE.1.max(Self::ANCHOR.1),
        );
        let z = Span(
            y.0,
            (Self::FACE.1 / 2.0 + Self::BOX_H.1).max(Self::ANCHOR.1 / 2.0) + Self::ANCHOR.1 / 2.0,
        );
        [x, y, z]
    }
}

/// Rolled I/H-beam.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct IBeamParams {
    /// Length along x.
    pub length: f64,
    /// Overall height.
    pub height: f64,
    /// Flange width.
    pub flange_width: f64,
    /// Web thickness.
    pub web: f64,
    /// Flange thickness.
    pub flange: f64,
    /// Root fillet radius between web and flanges.
    pub root_radius: f64,
}

impl IBeamParams {
    const LENGTH: Span = Span(1000.0, 3000.0);
    const HEIGHT: Span = Span(200.0, 600.0);
    const FLANGE_W: Span = Span(100.0, 300.0);
    const WEB: Span = Span(6.0, 15.0);
    const FLANGE: Span = Span(10.0, 25.0);
    const ROOT: Span = Span(8.0, 20.0);
}

impl Part for IBeamParams {
    fn sample<R: Rng + ?Sized>(rng: &mut R) -> Self {
        Self {
            length: Self::LENGTH.sample(rng),
            height: Self::HEIGHT.sample(rng),
            flange_width: Self::FLANGE_W.sample(rng),
            web: Self::WEB.sample(rng),
            flange: Self::FLANGE.sample(rng),
            root_radius: Self::ROOT.sample(rng),
        }
    }

    fn build(&self) -> TriangleMesh {
        let (b, h, tw, tf, r) = (
            self.flange_width / 2.0,
            self.height,
            self.web / 2.0,
            self.flange,
            self.root_radius,
        );
        // Right half from the bottom flange to the top flange; the left half mirrors it.
        let mut right: Vec<V2> = vec![[b, 0.0], [b, tf]];
        right.extend(arc([tw + r, tf + r], r, -FRAC_PI_2, -PI, 6));
        right.extend(arc([tw + r, h - tf - r], r, PI, FRAC_PI_2, 6));
        right.extend([[b, h - tf], [b, h]]);
        let mut outline = right.clone();
        outline.extend(right.iter().rev().map(|p| [-p[0], p[1]]));
        place(
            extrude(&outline, self.length, Caps::Both),
            [0.0; 3],
            [Y, Z, X],
        )
    }

    fn envelope() -> [Span; 3] {
        [Self::LENGTH, Self::FLANGE_W, Self::HEIGHT]
    }
}

/// Welded T-joint: a web plate fillet-welded on both sides onto a base plate.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct TJointParams {
    /// Seam length along x.
    pub length: f64,
    /// Base plate width.
    pub base_width: f64,
    /// Base plate thickness.
    pub base_thickness: f64,
    /// Web plate height above the base.
    pub web_height: f64,
    /// Web plate thickness.
    pub web_thickness: f64,
    /// Fillet leg length.
    pub leg: f64,
    /// Bead convexity as a share of the leg.
    pub convexity: f64,
}

impl TJointParams {
    const LENGTH: Span = Span(300.0, 600.0);
    const BASE_W: Span = Span(200.0, 350.0);
    const BASE_T: Span = Span(10.0, 20.0);
    const WEB_H: Span = Span(150.0, 280.0);
    const WEB_T: Span = Span(10.0, 20.0);
    const LEG: Span = Span(10.0, 18.0);
    const CONVEX: Span = Span(0.05, 0.2);
}

impl Part for TJointParams {
    fn sample<R: Rng + ?Sized>(rng: &mut R) -> Self {
        Self {
            length: Self::LENGTH.sample(rng),
            base_width: Self::BASE_W.sample(rng),
            base_thickness: Self::BASE_T.sample(rng),
            web_height: Self::WEB_H.sample(rng),
            web_thickness: Self::WEB_T.sample(rng),
            leg: Self::LEG.sample(rng),
            convexity: Self::CONVEX.sample(rng),
        }
    }

    fn build(&self) -> TriangleMesh {
        let (l, tb, tw, a) = (
            self.length,
            self.base_thickness,
            self.web_thickness / 2.0,
            self.leg,
        );
        // Bead face from the toe on the base to the toe on the web, bulging outwards.
        let face: Vec<V2> = (0..=8)
            .map(|k| {
                let t = k as f64 / 8.0;
                let bulge = self.convexity * a * (PI * t).sin() / std::f64::consts::SQRT_2;
                [tw + a * (1.0 - t) + bulge, tb + a * t + bulge]
            })
            .collect();
        let mut section = face.clone();
        section.push([tw, tb]);
        let bead = union([
            sweep(&face, l),
            polygon(&section),
            place(polygon(&section), [0.0, 0.0, l], [X, Y, Z]),
        ]);
        let bead = place(bead, [0.0; 3], [Y, Z, X]);
        union([
            cuboid(
                [0.0, -self.base_width / 2.0, 0.0],
                [l, self.base_width / 2.0, tb],
                Caps::Both,
            ),
            cuboid(
                [0.0, -tw, tb],
                [l, tw, tb + self.web_height],
                Caps::NearOnly,
            ),
            mirror(bead.clone(), 1),
            bead,
        ])
    }

    fn envelope() -> [Span; 3] {
        let z = Span(
            Self::BASE_T.0 + Self::WEB_H.0,
            Self::BASE_T.1 + Self::WEB_H.1,
        );
        [Self::LENGTH, Self::BASE_W, z]
    }
}

/// L/angle mounting bracket.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct BracketParams {
    /// Width along x.
    pub width: f64,
    /// Base leg length along y.
    pub base: f64,
    /// Upright leg height along z.
    pub upright: f64,
    /// Sheet thickness.
    pub thickness: f64,
    /// Inner bend radius as a multiple of the thickness.
    pub bend: f64,
    /// Hole radius.
    pub hole_radius: f64,
    /// Extra half-length of the upright's slots (0: round holes).
    pub slot: f64,
    /// Holes per leg (1 or 2).
    pub holes: usize,
    /// Whether a triangular gusset stiffens the bend.
    pub gusset: bool,
}

impl BracketParams {
    const WIDTH: Span = Span(100.0, 220.0);
    const BASE: Span = Span(100.0, 200.0);
    const UPRIGHT: Span = Span(100.0, 220.0);
    const THICK: Span = Span(8.0, 15.0);
    const BEND: Span = Span(1.0, 2.0);
    const HOLE_R: Span = Span(8.0, 16.0);
    const SLOT: Span = Span(0.0, 6.0);
}

impl Part for BracketParams {
    fn sample<R: Rng + ?Sized>(rng: &mut R) -> Self {
        let gusset = rng.random_bool(0.5);
        Self {
            width: Self::WIDTH.sample(rng),
            base: Self::BASE.sample(rng),
            upright: Self::UPRIGHT.sample(rng),
            thickness: Self::THICK.sample(rng),
            bend: Self::BEND.sample(rng),
            hole_radius: Self::HOLE_R.sample(rng),
            slot: Self::SLOT.sample(rng),
            holes: if gusset { 2 } else { rng.random_range(1..=2) },
            gusset,
        }
    }

    fn build(&self) -> TriangleMesh {
        let (w, t) = (self.width, self.thickness);
        let ri = self.bend * t;
        let ro = ri + t;
        let xs: Vec<f64> = match self.holes {
            1 => vec![w / 2.0],
            _ => vec![w / 4.0, 3.0 * w / 4.0],
        };
        let r = self.hole_radius;
        let leg = |length: f64, half: V2| {
            let holes: Vec<Hole> = xs
                .iter()
                .map(|&x| Hole {
                    center: [x, length / 2.0],
                    half,
                    corner: r,
                    depth: None,
                })
                .collect();
            holed_plate(w, length, t, &holes, 24)
        };
        let mut parts = vec![
            place(leg(self.base - ro, [r, r]), [0.0, ro, 0.0], [X, Y, Z]),
            place(
                leg(self.upright - ro, [r, r + self.slot]),
                [0.0, 0.0, ro],
                [X, Z, Y],
            ),
            place(
                revolve_arc(
                    &[[ri, 0.0], [ro, 0.0], [ro, w], [ri, w], [ri, 0.0]],
                    12,
                    PI,
                    1.5 * PI,
                ),
                [0.0, ro, ro],
                [Y, Z, X],
            ),
        ];
        if self.gusset {
            let rib = [
                [t, t],
                [t + 0.6 * (self.base - t), t],
                [t, t + 0.6 * (self.upright - t)],
            ];
            parts.push(place(
                extrude(&rib, t, Caps::Both),
                [(w - t) / 2.0, 0.0, 0.0],
                [Y, Z, X],
            ));
        }
        union(parts)
    }

    fn envelope() -> [Span; 3] {
        [Self::WIDTH, Self::BASE, Self::UPRIGHT]
    }
}

/// High-speed train nose cone: a lofted shell, open at the cab joint, tapering to a low,
/// rounded tip.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct NoseConeParams {
    /// Length from the cab joint to the tip, along +x.
    pub length: f64,
    /// Width at the cab joint.
    pub width: f64,
    /// Height at the cab joint.
    pub height: f64,
    /// Tip height as a share of the height.
    pub tip: f64,
    /// Plan-view bluntness exponent (larger: blunter).
    pub bluntness: f64,
    /// Roof-line exponent (smaller: longer slope).
    pub slope: f64,
    /// Cross-section superellipse exponent (2: ellipse, larger: boxier).
    pub section: f64,
    /// Windscreen start, as a share of the length from the cab joint.
    pub windscreen_start: f64,
    /// Windscreen length as a share of the length.
    pub windscreen_length: f64,
    /// Windscreen half-angle around the section (degrees from the top).
    pub windscreen_half_angle: f64,
    /// Windscreen recess depth.
    pub windscreen_depth: f64,
}

impl NoseConeParams {
    const LENGTH: Span = Span(2500.0, 4500.0);
    const WIDTH: Span = Span(2800.0, 3100.0);
    const HEIGHT: Span = Span(2600.0, 3100.0);
    const TIP: Span = Span(0.12, 0.25);
    const BLUNT: Span = Span(1.8, 2.6);
    const SLOPE: Span = Span(1.2, 1.6);
    const SECTION: Span = Span(2.4, 3.5);
    const WS_START: Span = Span(0.2, 0.3);
    const WS_LEN: Span = Span(0.18, 0.26);
    const WS_HALF: Span = Span(30.0, 45.0);
    const WS_DEPTH: Span = Span(80.0, 150.0);

    /// Section centre height, half-width and half-height at `t` (0: cab joint, 1: tip).
    fn section_at(&self, t: f64) -> (f64, f64, f64) {
        let taper = |k: f64| (1.0 - t.powf(k)).max(0.0).powf(1.0 / k);
        let zt = self.tip * self.height;
        let top = zt + (self.height - zt) * taper(self.slope);
        let bottom = zt * (1.0 - taper(2.5));
        (
            (top + bottom) / 2.0,
            self.width / 2.0 * taper(self.bluntness),
            (top - bottom) / 2.0,
        )
    }

    /// Surface point at `t` and section angle `theta` (π/2: top), pushed in by the windscreen
    /// recess.
    fn point(&self, t: f64, theta: f64) -> [f64; 3] {
        let (zc, a, b) = self.section_at(t);
        let e = 2.0 / self.section;
        let (c, sn) = (theta.cos(), theta.sin());
        let (y, z) = (
            a * c.signum() * c.abs().powf(e),
            b * sn.signum() * sn.abs().powf(e),
        );
        let edge = |v: f64, lo: f64, hi: f64, soft: f64| {
            ((v - lo) / soft).clamp(0.0, 1.0) * ((hi - v) / soft).clamp(0.0, 1.0)
        };
        let half = self.windscreen_half_angle.to_radians();
        let mask = edge(
            t,
            self.windscreen_start,
            self.windscreen_start + self.windscreen_length,
            0.01,
        ) * edge(theta, FRAC_PI_2 - half, FRAC_PI_2 + half, 0.03);
        let norm = (y * y + z * z).sqrt().max(1e-9);
        let k = (1.0 - self.windscreen_depth * mask / norm).max(0.0);
        [t * self.length, k * y, zc + k * z]
    }
}

impl Part for NoseConeParams {
    fn sample<R: Rng + ?Sized>(rng: &mut R) -> Self {
        Self {
            length: Self::LENGTH.sample(rng),
            width: Self::WIDTH.sample(rng),
            height: Self::HEIGHT.sample(rng),
            tip: Self::TIP.sample(rng),
            bluntness: Self::BLUNT.sample(rng),
            slope: Self::SLOPE.sample(rng),
            section: Self::SECTION.sample(rng),
            windscreen_start: Self::WS_START.sample(rng),
            windscreen_length: Self::WS_LEN.sample(rng),
            windscreen_half_angle: Self::WS_HALF.sample(rng),
            windscreen_depth: Self::WS_DEPTH.sample(rng),
        }
    }

    fn build(&self) -> TriangleMesh {
        let (nu, nv) = (96, 72);
        let theta = |i: usize| std::f64::consts::TAU * i as f64 / nu as f64 - FRAC_PI_2;
        grid(nu, nv, true, |i, j| {
            self.point(j as f64 / nv as f64, theta(i))
        })
    }

    fn envelope() -> [Span; 3] {
        [Self::LENGTH, Self::WIDTH, Self::HEIGHT]
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;
    use rand_chacha::ChaCha8Rng;

    #[test]
    fn names_round_trip_and_unknown_names_fail() {
        for f in PartFamily::ALL {
            assert_eq!(f.to_string().parse::<PartFamily>().unwrap(), f);
        }
        assert!(matches!(
            "tram".parse::<PartFamily>(),
            Err(SynthError::UnknownFamily(_))
        ));
    }

    #[test]
    fn every_family_builds_a_part_within_its_envelope() {
        for f in PartFamily::ALL {
            let env = f.envelope();
            for seed in 0..24 {
                let mut rng = ChaCha8Rng::seed_from_u64(seed);
                let part = sample_part(f, 512, &mut rng).unwrap();
                assert_eq!(part.params.family(), f);
                assert!(
                    part.mesh.triangles.len() > 20,
                    "{f}: {} triangles",
                    part.mesh.triangles.len()
                );
                assert!(part.mesh.area() > 0.0);
                assert_eq!(part.cloud.len(), 512);
                part.cloud.validate().unwrap();
                let m = TriangleMesh {
                    vertices: part.mesh.vertices.clone(),
                    triangles: vec![],
                };
                let (lo, hi) = PointCloud::from_points(m.vertices).bounds().unwrap();
                for k in 0..3 {
                    let extent = f64::from(hi[k] - lo[k]);
                    assert!(
                        env[k].contains(extent),
                        "{f} seed {seed} axis {k}: {extent} not in {:?}",
                        env[k]
                    );
                }
            }
        }
    }

    #[test]
    fn same_seed_same_cloud_different_seed_different_cloud() {
        for f in PartFamily::ALL {
            let cloud = |seed| {
                sample_part(f, 256, &mut ChaCha8Rng::seed_from_u64(seed))
                    .unwrap()
                    .cloud
            };
            assert_eq!(cloud(3), cloud(3), "{f}");
            assert_ne!(cloud(3), cloud(4), "{f}");
        }
    }

    #[test]
    fn zero_points_is_an_error() {
        let mut rng = ChaCha8Rng::seed_from_u64(0);
        assert!(matches!(
            sample_part(PartFamily::IBeam, 0, &mut rng),
            Err(SynthError::ZeroPoints)
        ));
    }

    #[test]
    fn plate_holes_remove_exactly_their_area() {
        let plate = holed_plate(100.0, 60.0, 0.0, &[Hole::circle([30.0, 30.0], 10.0)], 64);
        // Two faces (thickness 0) of area 6000 − π·100 (the 64-gon is a hair smaller than the circle).
        let expected = 2.0 * (6000.0 - PI * 100.0);
        assert!(
            (plate.area() - expected).abs() < 0.01 * expected,
            "{}",
            plate.area()
        );
        let mut rng = ChaCha8Rng::seed_from_u64(1);
        let cloud = plate.sample_surface(5000, &mut rng);
        let inside = cloud
            .points
            .iter()
            .filter(|p| (p[0] - 30.0).hypot(p[1] - 30.0) < 9.5)
            .count();
        assert_eq!(inside, 0, "no samples inside the hole");
    }

    #[test]
    fn wheelset_has_standard_gauge_wheels() {
        let mut rng = ChaCha8Rng::seed_from_u64(5);
        let part = sample_part(PartFamily::Wheelset, 4096, &mut rng).unwrap();
        let PartParams::Wheelset(p) = &part.params else {
            panic!("not a wheelset")
        };
        // Tread points: radius within 2 mm of the tape-circle radius; their |y| spans the rim.
        let r = p.wheel_diameter / 2.0;
        let tread: Vec<f64> = part
            .cloud
            .points
            .iter()
            .filter(|q| (f64::from(q[0]).hypot(f64::from(q[2])) - r).abs() < 2.0)
            .map(|q| f64::from(q[1]).abs())
            .collect();
        assert!(tread.len() > 20);
        let inner = tread.iter().copied().fold(f64::INFINITY, f64::min);
        assert!(
            inner > p.back_to_back / 2.0 && inner < p.back_to_back / 2.0 + 60.0,
            "{inner}"
        );
    }
}
