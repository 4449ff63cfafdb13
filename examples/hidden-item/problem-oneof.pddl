; As problem.pddl, with a uniform belief written with `oneof` and no :init (the true
; state is drawn from the belief).
(define (problem find-the-key-uniform)
  (:domain hidden-item)
  (:objects key - item box-a box-b - container)
  (:init-belief
    (oneof
      (and (in key box-a) (not (in key box-b)))
      (and (not (in key box-a)) (in key box-b)))
  )
  (:goal (holding key))
  (:goal-reward 50)
  (:metric maximize (total-reward))
)
