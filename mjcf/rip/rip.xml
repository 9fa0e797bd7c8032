<!-- Rotary (Furuta) inverted pendulum with gear backlash, Coulomb friction and the paper's input gain.
     Parameters follow equation (11) and the printed constants A_p ... I_p (see README.md).
     alpha = 0 is the upright pendulum; the arm turns about +z, the pendulum about the arm's radial axis,
     -x, so that alpha > 0 leans towards +theta and every term of (9)-(10) has the paper's sign. -->
<mujoco model="rip">
  <compiler angle="radian" autolimits="true"/>

  <option timestep="0.001" integrator="RK4"/>

  <default>
    <default class="rip">
      <geom contype="0" conaffinity="0" group="1"/>
      <default class="visual">
        <geom mass="0" rgba="0.7 0.7 0.75 1"/>
      </default>
    </default>
  </default>

  <worldbody>
    <light pos="0 0 3" dir="0 0 -1"/>
    <body name="base" childclass="rip">
      <geom class="visual" type="cylinder" size="0.08 0.2" pos="0 0 0.2" rgba="0.25 0.25 0.3 1"/>
      <body name="arm" pos="0 0 0.42">
        <!-- motor side of the gear: armature = J_b minus the arm rod = 2.9504 kg m^2 (reflected motor
             and gear inertia; J_b = A_p - m_p r_a^2 = 2.975 kg m^2 in all); arm damping F_p, elasticity
             H_p and Coulomb friction G_p act here -->
        <joint name="motor" type="hinge" axis="0 0 1" armature="2.95039279421" damping="14.283" stiffness="1.72"
               frictionloss="1.428" solreffriction="0.002 1"/>
        <!-- gear play: the arm turns up to +-play relative to the motor (default 0.005 rad); the stop's
             spring-damper is set from play_frequency and play_restitution in code (1000 rad/s, e = 0.5) -->
        <joint name="play" type="hinge" axis="0 0 1" range="-0.005 0.005" solreflimit="0.0039173 0.25528"
               solimplimit="0.99 0.999 0.001"/>
        <!-- the arm as a uniform rod of 0.5 kg and length r_a: centre of mass at r_a/2, m r_a^2/12 about
             its centre, m r_a^2/3 = 0.0246 kg m^2 about the motor axis -->
        <inertial pos="0.192082785 0 0" mass="0.5" diaginertia="5.625e-5 0.0061492994 0.0061492994"/>
        <geom class="visual" type="capsule" fromto="0 0 0 0.38416557 0 0" size="0.015"/>
        <!-- pendulum pivot at the arm's tip, r_a = 0.3842 m -->
        <body name="pendulum" pos="0.38416557 0 0">
          <!-- axis -x: alpha > 0 tilts the pendulum towards +theta (the arm's direction of travel), the
               sign convention of the paper's (9)-(10); pendulum damping E_p, pivot Coulomb friction 0 -->
          <joint name="pendulum" type="hinge" axis="-1 0 0" damping="0.0132" frictionloss="0"/>
          <!-- uniform rod m_p = 2.1412 kg, l_p = 0.5762 m: I = m l^2/12 about its centre, B_p = m l^2/3 -->
          <inertial pos="0 0 0.28812417" mass="2.14116539" diaginertia="0.05925 0.05925 1e-5"/>
          <geom class="visual" type="capsule" fromto="0 0 0 0 0 0.57624835" size="0.012" rgba="0.85 0.3 0.2 1"/>
        </body>
      </body>
    </body>
  </worldbody>

  <tendon>
    <!-- the arm angle theta_a = motor + play -->
    <fixed name="arm_angle">
      <joint joint="motor" coef="1"/>
      <joint joint="play" coef="1"/>
    </fixed>
  </tendon>

  <actuator>
    <!-- input gain I_p: the torque on the motor is I_p u, u the amplifier's command voltage; |u| <= 10 V,
         the standard analogue command range of servo amplifiers and DAQ outputs (torque 63.8 N m) -->
    <motor name="motor" joint="motor" gear="6.38" ctrlrange="-10 10"/>
  </actuator>

  <sensor>
    <jointpos name="pendulum_angle" joint="pendulum"/>
    <jointpos name="motor_angle" joint="motor"/>
    <tendonpos name="arm_angle" tendon="arm_angle"/>
  </sensor>

  <keyframe>
    <key name="upright" qpos="0 0 0"/>
  </keyframe>
</mujoco>
