//! A state plus the reference texture to a picture.

use crate::parameters::state_from_parameters;
use crate::plausible::Plausibility;
use crate::SynthesisError;
use candide::{
    Auv, Camera, FaceState, Frame, ImagePoint, Mask, Model, Renderer, ShapedFace, Texture,
};
use facecodec_protocol::{Header, TexturePatch};
use glam::DVec2;
use std::sync::Arc;

/// Renders Candide textured with a reference frame, for one stream's geometry (camera,
/// shape, model scale, AU set, base state: what the Header and Recalibration packets
/// carry). The decoder draws every frame with it; the encoder can draw the same.
#[derive(Debug, Clone)]
pub struct Synthesizer {
    model: Model,
    renderer: Renderer,
    width: usize,
    height: usize,
    camera: Camera,
    units: Vec<Auv>,
    shape: Vec<f64>,
    scale: f64,
    base: Vec<f32>,
    /// The reference frames are drawn from, prepared for the renderer (shared with
    /// `kept`: switching references prepares nothing again).
    texture: Option<Arc<Texture>>,
    /// The texture's vertex positions (the state it was taken at).
    source: Vec<DVec2>,
    /// The references kept (SPEC §4.8): 0 the last whole texture, 1 the last patched
    /// picture, each with the state it was taken at; and the one drawn from.
    kept: [Option<(Arc<Texture>, FaceState)>; 2],
    current: usize,
    /// A flat grey stand-in for a texture that never came (not a texture).
    grey: Option<Arc<Texture>>,
    target: Vec<ImagePoint>,
    /// SPEC §5.5's bounds for this geometry: every rendered vector is clamped into them.
    bounds: Plausibility,
}

impl Synthesizer {
    /// For the geometry of a stream header (no texture yet).
    pub fn new(model: Model, header: &Header) -> Result<Synthesizer, SynthesisError> {
        let (w, h) = (header.width as usize, header.height as usize);
        let mut s = Synthesizer {
            renderer: Renderer::new(&model, w, h, header.chroma_siting),
            model,
            width: w,
            height: h,
            camera: header.camera,
            units: Vec::new(),
            shape: Vec::new(),
            scale: 1.0,
            base: Vec::new(),
            texture: None,
            source: Vec::new(),
            kept: [None, None],
            current: 0,
            grey: None,
            target: Vec::new(),
            bounds: Plausibility::new(&header.camera, w, h, &header.base, &header.aus),
        };
        s.set_header(header)?;
        Ok(s)
    }

    /// A new header: a new frame size drops the texture; the geometry is the header's.
    pub fn set_header(&mut self, header: &Header) -> Result<(), SynthesisError> {
        if header.shape.len() != self.model.shape_units.len() {
            return Err(SynthesisError::Shape {
                got: header.shape.len(),
                expected: self.model.shape_units.len(),
            });
        }
        let (w, h) = (header.width as usize, header.height as usize);
        if (w, h) != (self.width, self.height) || self.renderer_siting() != header.chroma_siting {
            self.renderer = Renderer::new(&self.model, w, h, header.chroma_siting);
            self.width = w;
            self.height = h;
            self.texture = None;
            self.grey = None;
            self.source.clear();
            self.kept = [None, None];
            self.current = 0;
        }
        // The eyes of stream 1.5 (SPEC §4.10); earlier streams as their encoders drew them.
        self.renderer.set_closing_lids(header.minor_version >= 5);
        self.camera = header.camera;
        self.units = header.aus.clone();
        self.shape = header.shape.iter().map(|&v| v as f64).collect();
        self.scale = header.model_scale;
        self.base = header.base.clone();
        self.bounds = Plausibility::new(&self.camera, w, h, &self.base, &self.units);
        Ok(())
    }

    fn renderer_siting(&self) -> candide::ChromaSiting {
        self.renderer.siting()
    }

    /// A new calibration (Recalibration packet): shape, scale and base state. The
    /// texture keeps the vertex positions it was taken at. False (and nothing changes)
    /// for values that do not fit the stream or are not finite.
    pub fn recalibrate(&mut self, model_scale: f64, shape: &[f32], base: &[f32]) -> bool {
        if shape.len() != self.model.shape_units.len()
            || !model_scale.is_finite()
            || base.len() != self.base.len()
            || !shape.iter().chain(base).all(|v| v.is_finite())
        {
            return false;
        }
        self.shape = shape.iter().map(|&v| v as f64).collect();
        self.scale = model_scale;
        self.base = base.to_vec();
        self.bounds = Plausibility::new(
            &self.camera,
            self.width,
            self.height,
            &self.base,
            &self.units,
        );
        true
    }

    pub fn model(&self) -> &Model {
        &self.model
    }

    pub fn size(&self) -> (usize, usize) {
        (self.width, self.height)
    }

    pub fn camera(&self) -> &Camera {
        &self.camera
    }

    /// The base state (of the header or the last recalibration) as a parameter vector.
    pub fn base(&self) -> &[f32] {
        &self.base
    }

    /// Whether a reference texture was received (a grey stand-in is not one).
    pub fn has_texture(&self) -> bool {
        self.texture.is_some()
    }

    pub fn texture(&self) -> Option<&Frame> {
        self.texture.as_deref().map(Texture::frame)
    }

    /// The model state of a parameter vector under the current shape and scale.
    pub fn state(&self, values: &[f32]) -> FaceState {
        state_from_parameters(&self.model, values, &self.units, &self.shape, self.scale)
    }

    /// `texture` becomes the reference, taken at the current base state (what a
    /// ReferenceTexture packet means).
    pub fn set_texture(&mut self, texture: Frame) -> Result<(), SynthesisError> {
        let state = self.state(&self.base.clone());
        self.set_reference(texture, &state)
    }

    /// `texture` becomes the reference, taken at `state` (reference 0 of SPEC §4.8; the
    /// last patched picture is dropped).
    pub fn set_reference(
        &mut self,
        texture: Frame,
        state: &FaceState,
    ) -> Result<(), SynthesisError> {
        self.check_size(&texture)?;
        let texture = Arc::new(Texture::new(texture));
        self.bind(texture.clone(), state)?;
        self.kept = [Some((texture, state.clone())), None];
        self.current = 0;
        Ok(())
    }

    /// Adds a refinement (SPEC §4.2.2, codec 4) to reference 0, the last whole texture,
    /// itself: its face at a finer step. Reference 1 is kept.
    pub fn refine_texture(&mut self, patch: &TexturePatch) -> Result<(), SynthesisError> {
        let Some((texture, state)) = &mut self.kept[0] else {
            return Err(SynthesisError::NoTexture);
        };
        // A new texture, not one changed in place: the drawn one may share it.
        let mut frame = texture.frame().clone();
        patch.apply(&mut frame).map_err(SynthesisError::Patch)?;
        *texture = Arc::new(Texture::new(frame));
        if self.current == 0 {
            let (texture, state) = (texture.clone(), state.clone());
            self.bind(texture, &state)?;
        }
        Ok(())
    }

    /// Which reference frames are drawn from (SPEC §4.8): 0 the last whole texture, 1
    /// the last patched picture.
    pub fn current_reference(&self) -> usize {
        self.current
    }

    /// Drops reference 1 (the encoder, for a receiver that joined after it: the next
    /// patch must mean the same to both); frames are drawn from reference 0.
    pub fn forget_patched_reference(&mut self) -> Result<(), SynthesisError> {
        self.use_reference(0)?;
        self.kept[1] = None;
        Ok(())
    }

    /// Whether reference `index` is kept.
    pub fn has_reference(&self, index: usize) -> bool {
        self.kept.get(index).is_some_and(Option::is_some)
    }

    /// Draws from reference `index` from now on; false (nothing changes) if it is not
    /// kept.
    pub fn use_reference(&mut self, index: usize) -> Result<bool, SynthesisError> {
        if index == self.current {
            return Ok(self.has_reference(index));
        }
        let Some(Some((texture, state))) = self.kept.get(index).cloned() else {
            return Ok(false);
        };
        self.bind(texture, &state)?;
        self.current = index;
        Ok(true)
    }

    /// A texture must be of the stream's frame size.
    fn check_size(&self, frame: &Frame) -> Result<(), SynthesisError> {
        if (frame.width(), frame.height()) != (self.width, self.height) {
            return Err(SynthesisError::TextureSize {
                got_width: frame.width(),
                got_height: frame.height(),
                width: self.width,
                height: self.height,
            });
        }
        Ok(())
    }

    /// The texture and its vertex positions that frames are drawn from.
    fn bind(&mut self, texture: Arc<Texture>, state: &FaceState) -> Result<(), SynthesisError> {
        self.check_size(texture.frame())?;
        let face = ShapedFace::new(&self.model, &state.shape)?;
        self.source = face.project_positions(&self.camera, state)?;
        self.texture = Some(texture);
        Ok(())
    }

    /// The picture of `values` with `patch` added becomes the reference, taken at the
    /// state drawn for `values` (SPEC §4.2, codec 3); returns that picture, which is
    /// what the frame shows.
    pub fn patch_reference(
        &mut self,
        values: &[f32],
        patch: &TexturePatch,
    ) -> Result<Frame, SynthesisError> {
        let mut picture = self.render_for_reference(values)?;
        patch.apply(&mut picture).map_err(SynthesisError::Patch)?;
        let state = self.drawn_state(values);
        self.set_patched_reference(picture.clone(), &state)?;
        Ok(picture)
    }

    /// A patched picture taken at `state` becomes reference 1 (SPEC §4.8) and is drawn
    /// from; reference 0 stays.
    pub fn set_patched_reference(
        &mut self,
        picture: Frame,
        state: &FaceState,
    ) -> Result<(), SynthesisError> {
        self.check_size(&picture)?;
        let picture = Arc::new(Texture::new(picture));
        self.bind(picture.clone(), state)?;
        self.kept[1] = Some((picture, state.clone()));
        self.current = 1;
        Ok(())
    }

    /// The picture of `values` that a patch is added to (SPEC §4.2, codec 3): drawn as
    /// [`Self::render`] does but with Catmull-Rom look-ups, because it becomes the next
    /// reference and is resampled again (bilinear twice loses detail every generation).
    pub fn render_for_reference(&mut self, values: &[f32]) -> Result<Frame, SynthesisError> {
        let state = self.drawn_state(values);
        self.renderer.set_sharp(true);
        let picture = self.render_state(&state, None);
        self.renderer.set_sharp(false);
        picture
    }

    /// The state [`Self::render`] draws for a parameter vector: clamped into the
    /// plausible states (SPEC §5.5).
    pub fn drawn_state(&self, values: &[f32]) -> FaceState {
        let mut plausible = values.to_vec();
        self.bounds.clamp(&mut plausible, &self.base);
        self.state(&plausible)
    }

    /// SPEC §5.5's bounds of this stream's geometry.
    pub fn plausibility(&self) -> &Plausibility {
        &self.bounds
    }

    /// The picture of a parameter vector, clamped into the plausible states first
    /// (SPEC §5.5), so that no stream draws a broken face. Without a texture, a flat grey
    /// one stands in.
    pub fn render(&mut self, values: &[f32]) -> Result<Frame, SynthesisError> {
        let state = self.drawn_state(values);
        self.render_state(&state, None)
    }

    /// [`Self::render`]'s luma inside `region` (x0, y0, x1, y1, pels, inclusive), exactly;
    /// elsewhere, and the chroma, unspecified (see [`Renderer::set_luma_region`]).
    pub fn render_luma_in(
        &mut self,
        values: &[f32],
        region: [usize; 4],
    ) -> Result<Frame, SynthesisError> {
        let state = self.drawn_state(values);
        self.renderer.set_luma_region(Some(region));
        let picture = self.render_state(&state, None);
        self.renderer.set_luma_region(None);
        picture
    }

    /// The colour (Y, U, V) of an open mouth's interior that the reference cannot
    /// texture, from now on (SPEC §4.9).
    pub fn set_mouth_interior(&mut self, colour: [u8; 3]) {
        self.renderer.set_mouth_interior(colour);
    }

    /// The luma pixels (y·width + x) that [`Self::render`] fills with the flat
    /// mouth-interior colour for this parameter vector (before the depth test: the lips
    /// may cover a few); none without a texture.
    pub fn mouth_interior_pixels(
        &mut self,
        values: &[f32],
        pixels: &mut Vec<usize>,
    ) -> Result<(), SynthesisError> {
        pixels.clear();
        if self.texture.is_none() {
            return Ok(());
        }
        let state = self.drawn_state(values);
        self.project_target(&state)?;
        self.renderer
            .mouth_interior_pixels(&self.source, &self.target, pixels);
        Ok(())
    }

    /// `target` becomes the state's projected vertices.
    fn project_target(&mut self, state: &FaceState) -> Result<(), SynthesisError> {
        let face = ShapedFace::new(&self.model, &state.shape)?;
        face.project(
            &self.camera,
            &state.pose,
            &state.animation,
            &mut self.target,
        )?;
        Ok(())
    }

    /// The picture of a state (and, with `mask`, which pixels the face covers).
    /// Without a texture, a flat grey one at the base state stands in.
    pub fn render_state(
        &mut self,
        state: &FaceState,
        mask: Option<&mut Mask>,
    ) -> Result<Frame, SynthesisError> {
        if self.texture.is_none() {
            let base = self.state(&self.base.clone());
            let face = ShapedFace::new(&self.model, &base.shape)?;
            self.source = face.project_positions(&self.camera, &base)?;
            let (w, h) = (self.width, self.height);
            self.grey
                .get_or_insert_with(|| Arc::new(Texture::new(Frame::filled(w, h, 128, 128, 128))));
        }
        self.project_target(state)?;
        // Empty: the renderer copies the reference into it.
        let mut frame = Frame::filled(0, 0, 0, 0, 0);
        if let Some(texture) = self.texture.as_ref().or(self.grey.as_ref()) {
            self.renderer
                .render_texture(texture, &self.source, &self.target, &mut frame, mask)?;
        } else {
            frame = Frame::filled(self.width, self.height, 0, 0, 0);
        }
        Ok(frame)
    }
}
